"""Settings from environment variables (prefix ``DEIXIS_``), read once behind :func:`get_settings`."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Every setting, its environment variable (``DEIXIS_<NAME>``) and its default."""

    model_config = SettingsConfigDict(env_prefix="DEIXIS_", extra="ignore")

    data_dir: Path = Field(Path("data"), description="where the database, images and models live")
    database_url: str | None = Field(
        None, description="SQLAlchemy URL; default sqlite:///<data_dir>/deixis.db"
    )
    admin_token: str | None = Field(
        None, description="admin token; generated on first start and stored in <data_dir> if unset"
    )
    host: str = Field("127.0.0.1", description="address the game's web server binds")
    port: int = Field(8000, ge=1, le=65535, description="port of the game's web server")
    demo_port: int = Field(8080, ge=1, le=65535, description="port of the live 3D demo (viser)")

    @property
    def resolved_database_url(self) -> str:
        """The database URL, defaulting to SQLite inside the data directory."""
        return self.database_url or f"sqlite:///{(self.data_dir / 'deixis.db').resolve()}"


@lru_cache
def get_settings() -> Settings:
    """The process-wide settings (clear with ``get_settings.cache_clear()`` in tests)."""
    return Settings()
