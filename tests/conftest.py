"""Shared test configuration: test output (screenshots, images) goes to ./test-output."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def test_output_dir() -> Path:
    """Folder for artefacts a person may want to look at after a run."""
    path = ROOT / "test-output"
    path.mkdir(exist_ok=True)
    return path


@pytest.fixture(scope="session")
def seed_data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A data directory holding the built seed dataset (built once per test session, ~20 s)."""
    from sim.seed import load_seed_dataset

    data_dir = tmp_path_factory.mktemp("seed-data-shared")
    load_seed_dataset(data_dir, progress=False)
    return data_dir
