"""Service test fixtures: services started on a copy of a seeded fixture store."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from backend.services.bootstrap import Services, start_services
from backend.settings import Settings


def _settings(data_dir: Path) -> Settings:
    return Settings(data_dir=data_dir, seed_source="fixture", admin_token="t" * 20)


@pytest.fixture(scope="session")
def seeded_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A seeded data directory (fixture environments, synthetic answers, first model)."""
    data_dir = tmp_path_factory.mktemp("services-seeded")
    start_services(_settings(data_dir), say=lambda _m: None).close()
    return data_dir


@pytest.fixture
def services(seeded_store: Path, tmp_path: Path) -> Iterator[Services]:
    """Services on a fresh copy of the seeded store."""
    target = tmp_path / "data"
    shutil.copytree(seeded_store, target)
    running = start_services(_settings(target), say=lambda _m: None)
    yield running
    running.close()
