"""Store test fixtures: a migrated, empty database (SQLite; PostgreSQL too when
``DEIXIS_TEST_POSTGRES`` holds a server URL)."""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import Engine, create_engine, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.masks import encode_mask, mask_outline
from annotation_db.migrate import upgrade
from annotation_db.models import EnvironmentRow, Task
from annotation_db.queries import create_player, get_or_create_description
from annotation_db.session import make_engine, make_session_factory, transaction

POSTGRES_URL = os.environ.get("DEIXIS_TEST_POSTGRES")
BACKENDS = ["sqlite", *(["postgresql"] if POSTGRES_URL else [])]


def _postgres_admin(statement: str) -> None:
    assert POSTGRES_URL is not None
    admin = create_engine(POSTGRES_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as connection:
        connection.execute(text(statement))
    admin.dispose()


@pytest.fixture(params=BACKENDS)
def engine(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Engine]:
    """A migrated empty database: SQLite always, PostgreSQL too with DEIXIS_TEST_POSTGRES."""
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path / 'store.db'}"
    else:
        assert POSTGRES_URL is not None
        name = f"deixis_store_{uuid.uuid4().hex[:10]}"
        _postgres_admin(f"CREATE DATABASE {name}")
        url = make_url(POSTGRES_URL).set(database=name).render_as_string(hide_password=False)
    engine = make_engine(url)
    upgrade(engine)
    yield engine
    engine.dispose()
    if request.param != "sqlite":
        _postgres_admin(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")


@pytest.fixture
def factory(engine: Engine) -> sessionmaker[Session]:
    """Sessions on the migrated database."""
    return make_session_factory(engine)


@pytest.fixture
def one_task(factory: sessionmaker[Session]) -> int:
    """A stored environment t1 (objects a, b, c), the task 'left' in it and player p1."""
    mask = np.zeros((10, 20), bool)
    with transaction(factory) as session:
        masks = []
        for x in (2, 8, 14):
            m = mask.copy()
            m[3:7, x : x + 4] = True
            masks.append(m)
        session.add(
            EnvironmentRow(
                id="t1",
                category=1,
                image_png=b"png",
                image_width=20,
                image_height=10,
                object_ids=["a", "b", "c"],
                masks=[encode_mask(m) for m in masks],
                outlines=[mask_outline(m) for m in masks],
                feature_names=["x", "y"],
                features=[[0.2, 0.5], [0.5, 0.5], [0.8, 0.5]],
            )
        )
        description = get_or_create_description(session, "left")
        session.flush()
        task = Task(environment_id="t1", description_id=description.id, is_gold=False)
        session.add(task)
        create_player(session, "p1", "one", "token-1")
        session.flush()
        return task.id
