"""Replicas starting together on an empty database all migrate it (PostgreSQL: advisory lock)."""

from __future__ import annotations

import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from sqlalchemy.engine import make_url

from annotation_db.migrate import current_revision
from annotation_db.session import make_engine

from .conftest import POSTGRES_URL, _postgres_admin

ROOT = Path(__file__).resolve().parents[2]
# Each process imports and connects first, then waits for the common start time, so the
# upgrades really race (process start-up jitter would otherwise serialise them).
UPGRADE = (
    "import sys, time; from annotation_db.migrate import upgrade; "
    "from annotation_db.session import make_engine; engine = make_engine(sys.argv[1]); "
    "engine.connect().close(); time.sleep(max(0.0, float(sys.argv[2]) - time.time())); "
    "upgrade(engine)"
)


def _upgrade_in_processes_at_once(url: str, n: int = 4) -> list[str]:
    """Start n processes that each run upgrade(); the errors of those that failed."""
    start_at = str(time.time() + 4.0)
    processes = [
        subprocess.Popen(
            [sys.executable, "-c", UPGRADE, url, start_at],
            cwd=ROOT,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(n)
    ]
    errors = [p.communicate(timeout=120)[1] for p in processes]
    failed = [e for p, e in zip(processes, errors, strict=True) if p.returncode != 0]
    engine = make_engine(url)
    assert current_revision(engine) is not None
    engine.dispose()
    return failed


@pytest.mark.skipif(POSTGRES_URL is None, reason="needs DEIXIS_TEST_POSTGRES (a PostgreSQL URL)")
def test_upgrades_started_together_on_an_empty_postgresql_database_all_succeed() -> None:
    assert POSTGRES_URL is not None
    for _ in range(2):  # without the lock, one process lost the race in most tries
        name = f"deixis_migrate_{uuid.uuid4().hex[:10]}"
        _postgres_admin(f"CREATE DATABASE {name}")
        try:
            url = make_url(POSTGRES_URL).set(database=name).render_as_string(hide_password=False)
            assert _upgrade_in_processes_at_once(url) == []
        finally:
            _postgres_admin(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")


def test_upgrades_started_together_on_an_empty_sqlite_database_all_succeed(tmp_path: Path) -> None:
    assert _upgrade_in_processes_at_once(f"sqlite:///{tmp_path / 'store.db'}") == []
