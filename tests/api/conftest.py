"""API test fixtures: an app on a temporary database seeded with the small fixture.

The seeded database (environments, tasks, synthetic answers, first model) is built once per
session and copied for each test, so every test starts from the same fresh store. Every test
runs on SQLite; when ``DEIXIS_TEST_POSTGRES`` holds the URL of a PostgreSQL server (e.g.
``postgresql+psycopg://user@127.0.0.1:5432/postgres``) it runs on PostgreSQL too, each test on
its own database made from a seeded template database.
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from backend.api.main import create_app
from backend.services.bootstrap import Services, start_services
from backend.settings import Settings

ADMIN_TOKEN = "test-admin-token-0123456789"
POSTGRES_URL = os.environ.get("DEIXIS_TEST_POSTGRES")
BACKENDS = ["sqlite", *(["postgresql"] if POSTGRES_URL else [])]


def postgres_database_url(name: str) -> str:
    """The URL of database ``name`` on the test PostgreSQL server."""
    assert POSTGRES_URL is not None
    return make_url(POSTGRES_URL).set(database=name).render_as_string(hide_password=False)


def _postgres_admin(statement: str) -> None:
    assert POSTGRES_URL is not None
    engine = create_engine(POSTGRES_URL, isolation_level="AUTOCOMMIT")
    with engine.connect() as connection:
        connection.execute(text(statement))
    engine.dispose()


def make_settings(data_dir: Path, **overrides: object) -> Settings:
    """Settings for a test server in ``data_dir`` (fixture seed, known admin token)."""
    values: dict[str, object] = {
        "data_dir": data_dir,
        "seed_source": "fixture",
        "admin_token": ADMIN_TOKEN,
        "submit_rate_per_minute": 10_000,
        "gold_share": 0.0,
    }
    values.update(overrides)
    return Settings(**values)  # type: ignore[arg-type]


@pytest.fixture(scope="session")
def seeded_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A data directory holding a seeded, migrated database with a trained first model."""
    data_dir = tmp_path_factory.mktemp("seeded")
    services = start_services(make_settings(data_dir), say=lambda _m: None)
    services.close()
    return data_dir


@pytest.fixture(scope="session")
def postgres_template(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A seeded template database on the test PostgreSQL server."""
    name = f"deixis_template_{uuid.uuid4().hex[:10]}"
    _postgres_admin(f"CREATE DATABASE {name}")
    settings = make_settings(
        tmp_path_factory.mktemp("pg-seeded"), database_url=postgres_database_url(name)
    )
    start_services(settings, say=lambda _m: None).close()
    yield name
    _postgres_admin(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")


@pytest.fixture(params=BACKENDS)
def database_url(request: pytest.FixtureRequest) -> Iterator[str | None]:
    """None for SQLite in the data directory, else a fresh PostgreSQL database's URL."""
    if request.param == "sqlite":
        yield None
        return
    template = request.getfixturevalue("postgres_template")
    name = f"deixis_test_{uuid.uuid4().hex[:10]}"
    _postgres_admin(f"CREATE DATABASE {name} TEMPLATE {template}")
    yield postgres_database_url(name)
    _postgres_admin(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")


@pytest.fixture
def data_dir(seeded_template: Path, tmp_path: Path) -> Path:
    """A fresh copy of the seeded data directory."""
    target = tmp_path / "data"
    shutil.copytree(seeded_template, target)
    return target


@pytest.fixture
def settings_for(data_dir: Path, database_url: str | None) -> Callable[..., Settings]:
    """Settings of a test server on ``data_dir`` with some fields overridden."""
    return lambda **overrides: make_settings(data_dir, database_url=database_url, **overrides)


@pytest.fixture
def settings(settings_for: Callable[..., Settings]) -> Settings:
    """Settings of the test server."""
    return settings_for()


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    """A TestClient of the app (start-up and shutdown run)."""
    with TestClient(create_app(settings)) as test_client:
        yield test_client


@pytest.fixture
def services(client: TestClient) -> Services:
    """The running app's services (store, catalogue, registry)."""
    return client.app.state.services  # type: ignore[attr-defined]


@pytest.fixture
def admin() -> dict[str, str]:
    """Headers of the admin."""
    return {"Authorization": f"Bearer {ADMIN_TOKEN}"}


@pytest.fixture
def player(client: TestClient) -> dict[str, str]:
    """Headers of a new player."""
    response = client.post("/api/players", json={"display_name": "tester"})
    assert response.status_code == 201
    return {"X-Player-Token": response.json()["token"]}
