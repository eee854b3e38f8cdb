"""API test fixtures: an app on a temporary SQLite database seeded with the small fixture.

The seeded database (environments, tasks, synthetic answers, first model) is built once per
session and copied for each test, so every test starts from the same fresh store.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.api.main import create_app
from backend.services.bootstrap import Services, start_services
from backend.settings import Settings

ADMIN_TOKEN = "test-admin-token-0123456789"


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


@pytest.fixture
def data_dir(seeded_template: Path, tmp_path: Path) -> Path:
    """A fresh copy of the seeded data directory."""
    target = tmp_path / "data"
    shutil.copytree(seeded_template, target)
    return target


@pytest.fixture
def settings_for(data_dir: Path) -> Callable[..., Settings]:
    """Settings of a test server on ``data_dir`` with some fields overridden."""
    return lambda **overrides: make_settings(data_dir, **overrides)


@pytest.fixture
def settings(data_dir: Path) -> Settings:
    """Settings of the test server."""
    return make_settings(data_dir)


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
