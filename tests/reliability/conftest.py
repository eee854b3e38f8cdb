"""Reliability fixtures: a seeded data directory, live ``deixis serve`` processes, an app client.

The fixture-seeded store (4 small environments, 57 tasks, synthetic answers, first model) is
built once per session and copied for each test.
"""

from __future__ import annotations

import secrets
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.api.main import create_app
from backend.bench.reliability import NO_LIMIT, LiveServer, open_db, seed_data_dir
from backend.settings import Settings

#: A token unlikely to appear in any log by chance, so grepping the log for it means something.
ADMIN_TOKEN = "adm-" + secrets.token_urlsafe(24)
TABLES = ("players", "environments", "descriptions", "tasks", "selections", "model_versions",
          "retrain_jobs")


@pytest.fixture(scope="session")
def seeded_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A seeded, migrated data directory with a trained first model."""
    return seed_data_dir(tmp_path_factory.mktemp("reliability-seeded") / "data", ADMIN_TOKEN)


@pytest.fixture
def data_dir(seeded_template: Path, tmp_path: Path) -> Path:
    """A fresh copy of the seeded data directory."""
    target = tmp_path / "data"
    shutil.copytree(seeded_template, target)
    return target


@pytest.fixture
def live_server(data_dir: Path) -> Iterator[Callable[..., LiveServer]]:
    """Start ``deixis serve`` on ``data_dir`` with settings overridden; stopped after the test."""
    started: list[LiveServer] = []

    def start(**settings: object) -> LiveServer:
        server = LiveServer(data_dir, ADMIN_TOKEN, **settings)
        started.append(server)
        return server.start()

    yield start
    for server in started:
        server.stop()


def app_settings(data_dir: Path, **overrides: object) -> Settings:
    """Settings of an in-process app on ``data_dir``."""
    values: dict[str, object] = {
        "data_dir": data_dir,
        "seed_source": "fixture",
        "admin_token": ADMIN_TOKEN,
        "submit_rate_per_minute": NO_LIMIT,
        "submit_rate_per_address_per_minute": NO_LIMIT,
        "gold_share": 0.0,
    }
    values.update(overrides)
    return Settings(**values)  # type: ignore[arg-type]


@pytest.fixture
def client(data_dir: Path) -> Iterator[TestClient]:
    """A TestClient of the real app on a fresh copy of the store."""
    with TestClient(create_app(app_settings(data_dir))) as test_client:
        yield test_client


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


def row_counts(db_path: Path) -> dict[str, int]:
    """Rows in each table of the store."""
    with open_db(db_path) as connection:
        return {t: connection.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for t in TABLES}


@pytest.fixture
def counts(data_dir: Path) -> Callable[[], dict[str, int]]:
    """Rows in each table of the test's store, now."""
    return lambda: row_counts(data_dir / "deixis.db")
