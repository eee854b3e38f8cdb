"""Migration 0003 (human descriptions): an 0002 store upgrades with its data kept, and back."""

from __future__ import annotations

from pathlib import Path

import pytest
from alembic import command
from sqlalchemy import inspect, text
from sqlalchemy.exc import IntegrityError

from annotation_db.migrate import alembic_config, current_revision, upgrade
from annotation_db.session import make_engine

ROWS = [
    "INSERT INTO players (id, display_name, synthetic, created_at) "
    "VALUES ('p1', 'kept', 0, '2026-01-01 00:00:00')",
    "INSERT INTO environments (id, image_png, image_width, image_height, object_ids, masks, "
    "outlines, feature_names, features, created_at) VALUES ('e1', x'89', 2, 2, '[\"a\",\"b\"]', "
    "'[]', '[]', '[]', '[]', '2026-01-01 00:00:00')",
    "INSERT INTO descriptions (id, text) VALUES (1, 'red')",
    "INSERT INTO tasks (id, environment_id, description_id, is_gold) VALUES (1, 'e1', 1, 0)",
    "INSERT INTO selections (id, player_id, task_id, outcome, selected, client_id, synthetic, "
    "created_at) VALUES (1, 'p1', 1, 'selected', '[\"a\"]', 'client-1', 0, "
    "'2026-01-01 00:00:00')",
]
DESCRIPTION = (
    "INSERT INTO human_descriptions (player_id, environment_id, target, symbols, task_id, "
    "client_id, created_at) VALUES ('p1', 'e1', 'a', '[\"red\"]', 1, :cid, '2026-01-01 00:00:00')"
)


def test_upgrade_from_0002_keeps_the_data_and_adds_human_descriptions(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'old.db'}")
    upgrade(engine, "0002")
    with engine.begin() as connection:
        for statement in ROWS:
            connection.execute(text(statement))
    upgrade(engine)
    assert current_revision(engine) == "0003"
    with engine.connect() as connection:
        assert connection.execute(text("SELECT display_name FROM players")).scalar() == "kept"
        assert connection.execute(text("SELECT selected FROM selections")).scalar() == '["a"]'
        assert connection.execute(text("SELECT count(*) FROM tasks")).scalar() == 1
    with engine.begin() as connection:
        connection.execute(text(DESCRIPTION), {"cid": "d-1"})
    with pytest.raises(IntegrityError), engine.begin() as connection:  # exactly-once
        connection.execute(text(DESCRIPTION), {"cid": "d-1"})
    uniques = inspect(engine).get_unique_constraints("human_descriptions")
    assert any(u["column_names"] == ["client_id"] for u in uniques)
    engine.dispose()


def test_downgrade_to_0002_drops_only_the_new_table(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'down.db'}")
    upgrade(engine)
    with engine.begin() as connection:
        connection.execute(text(ROWS[0]))
    config = alembic_config(engine.url.render_as_string(hide_password=False))
    with engine.begin() as connection:
        config.attributes["connection"] = connection
        command.downgrade(config, "0002")
    assert "human_descriptions" not in inspect(engine).get_table_names()
    with engine.connect() as connection:
        assert connection.execute(text("SELECT count(*) FROM players")).scalar() == 1
    engine.dispose()
