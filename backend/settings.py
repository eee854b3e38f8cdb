"""Settings from environment variables (prefix ``DEIXIS_``), read once by :func:`get_settings`."""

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
    seed_source: str = Field(
        "auto",
        description="seed data on first start: 'sim' (the 22 paper environments), 'fixture' "
        "(a small generated set, for tests), 'auto' (sim if available, else fixture), 'none'",
    )
    max_body_bytes: int = Field(
        8 * 1024 * 1024, ge=1024, description="largest request body accepted (413 above)"
    )
    max_image_pixels: int = Field(
        4096 * 4096, ge=1, description="largest decoded image (width x height) /identify accepts"
    )
    submit_rate_per_minute: int = Field(
        120, ge=1, description="selection submits per minute allowed per client (429 above)"
    )
    submit_rate_per_address_per_minute: int = Field(
        1200, ge=1, description="selection and description submits per minute allowed per client "
        "address, all its players together (429 above); a classroom behind one NAT shares it"
    )
    selections_per_task: int = Field(
        10, ge=1, description="human answers a task needs before disagreement decides the order"
    )
    gold_share: float = Field(
        0.1, ge=0.0, le=1.0, description="share of served tasks that are gold"
    )
    player_goal: int = Field(30, ge=1, description="tasks per player shown by the progress bar")
    auto_retrain_every: int = Field(
        0, ge=0, description="retrain after this many new human selections (0: never automatically)"
    )
    identify_cache_size: int = Field(
        4096, ge=0, description="answers of /identify on stored environments kept in memory "
        "per model version (0: compute every time)"
    )
    describe_every: int = Field(
        4, ge=0, description="every n-th round of the game is a describe round (0: never)"
    )
    describe_rate_per_minute: int = Field(
        30, ge=1, description="descriptions a player may submit per minute (429 above)"
    )
    cors_origins: list[str] = Field(
        default_factory=list, description="origins allowed by CORS (none: closed, the default)"
    )

    @property
    def resolved_database_url(self) -> str:
        """The database URL, defaulting to SQLite inside the data directory."""
        return self.database_url or f"sqlite:///{(self.data_dir / 'deixis.db').resolve()}"


@lru_cache
def get_settings() -> Settings:
    """The process-wide settings (clear with ``get_settings.cache_clear()`` in tests)."""
    return Settings()
