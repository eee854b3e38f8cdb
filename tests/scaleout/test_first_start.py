"""A first deployment: two replicas start at the same time on an empty PostgreSQL database.

Known race (reported to the lead): ``annotation_db.migrate.upgrade`` takes no lock, so on an
empty PostgreSQL database the replica that loses the race to create ``alembic_version`` exits
(UniqueViolation on pg_type). Compose restarts it (``restart: unless-stopped``) and the second
start finds the schema in place; this test does the same and checks the store the pair made.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest
from sqlalchemy import create_engine, text

from backend.api.main import MODEL_POLL_SECONDS
from backend.bench.reliability import LiveServer

ADMIN_TOKEN = "first-start-token-0123456789"
SEED_COUNTS = {
    "environments": "SELECT count(*) FROM environments",
    "tasks": "SELECT count(*) FROM tasks",
    "synthetic answers": "SELECT count(*) FROM selections WHERE synthetic",
}


def start_like_compose(server: LiveServer) -> int:
    """Start ``server``; if it exits during start-up, start it once more. The restarts."""
    try:
        server.start()
        return 0
    except RuntimeError as exc:
        assert "exited at start" in str(exc), exc
        server.start()
        return 1


@pytest.fixture
def racing_replicas(tmp_path: Path, empty_database_url: str) -> Iterator[list[LiveServer]]:
    """Two replicas on the empty database, started together (as `docker compose up` does)."""
    servers = []
    for name in ("a", "b"):
        (tmp_path / name / "data").mkdir(parents=True)
        servers.append(LiveServer(tmp_path / name / "data", ADMIN_TOKEN,
                                  database_url=empty_database_url))
    try:
        with ThreadPoolExecutor(2) as pool:
            restarts = sum(pool.map(start_like_compose, servers))
        print(f"\nfirst start of two replicas together: {restarts} restarted after exiting")
        yield servers
    finally:
        for server in servers:
            server.stop()


def served_versions(servers: list[LiveServer]) -> set[str]:
    """The model versions the servers' /health name now."""
    return {httpx.get(f"{s.url}/health", timeout=10).json()["model_version"] for s in servers}


def test_replicas_starting_together_seed_once_and_serve_one_model(
    racing_replicas: list[LiveServer], empty_database_url: str, scalar: Callable[[str], object]
) -> None:
    """Both come up; the store holds one seed (as one process makes it); both serve one model."""
    engine = create_engine(empty_database_url)
    with engine.connect() as connection:
        made = {k: connection.execute(text(q)).scalar() for k, q in SEED_COUNTS.items()}
        active = [r[0] for r in connection.execute(
            text("SELECT version FROM model_versions WHERE active"))]
    engine.dispose()
    seeded_by_one_process = {k: scalar(q) for k, q in SEED_COUNTS.items()}
    assert made == seeded_by_one_process
    assert len(active) == 1
    deadline = time.monotonic() + MODEL_POLL_SECONDS + 5
    while served_versions(racing_replicas) != set(active):
        assert time.monotonic() < deadline, (served_versions(racing_replicas), active)
        time.sleep(0.2)
