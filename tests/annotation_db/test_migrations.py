"""Alembic migrations: an empty database upgrades to head, matching the models exactly."""

from __future__ import annotations

from pathlib import Path

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, inspect, text

from annotation_db.migrate import alembic_config, current_revision, upgrade
from annotation_db.models import Base
from annotation_db.session import make_engine

TABLES = {
    "players",
    "environments",
    "descriptions",
    "tasks",
    "selections",
    "model_versions",
    "retrain_jobs",
}


def test_empty_database_upgrades_to_head(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'empty.db'}")
    assert current_revision(engine) is None
    upgrade(engine)
    head = ScriptDirectory.from_config(alembic_config(str(engine.url))).get_current_head()
    assert current_revision(engine) == head
    assert set(inspect(engine).get_table_names()) >= TABLES
    upgrade(engine)  # a second start is a no-op
    assert current_revision(engine) == head
    engine.dispose()


def test_migrations_match_the_models(engine: Engine) -> None:
    with engine.connect() as connection:
        diff = compare_metadata(MigrationContext.configure(connection), Base.metadata)
    assert diff == []


def test_sqlite_runs_in_wal_mode_with_normal_sync_and_a_busy_timeout(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'wal.db'}")
    with engine.connect() as connection:
        assert connection.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert connection.execute(text("PRAGMA synchronous")).scalar() == 1  # NORMAL
        assert connection.execute(text("PRAGMA busy_timeout")).scalar() >= 1000
        assert connection.execute(text("PRAGMA foreign_keys")).scalar() == 1
    engine.dispose()


def test_client_id_is_unique_in_the_schema(engine: Engine) -> None:
    uniques = inspect(engine).get_unique_constraints("selections")
    assert any(u["column_names"] == ["client_id"] for u in uniques)


def test_upgrade_keeps_the_data_of_an_older_revision(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'old.db'}")
    upgrade(engine, "0001")
    with engine.begin() as connection:
        connection.execute(
            text(
                "INSERT INTO players (id, display_name, synthetic, created_at) "
                "VALUES ('p1', 'kept', 0, '2026-01-01 00:00:00')"
            )
        )
    upgrade(engine)
    with engine.connect() as connection:
        assert connection.execute(text("SELECT display_name FROM players")).scalar() == "kept"
    indexes = {i["name"] for i in inspect(engine).get_indexes("selections")}
    assert "ix_selections_player_task" in indexes
    engine.dispose()
