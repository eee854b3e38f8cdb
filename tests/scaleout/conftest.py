"""Scale-out fixtures: two real ``deixis serve`` processes on one PostgreSQL database.

Runs only when ``DEIXIS_TEST_POSTGRES`` holds a PostgreSQL server URL (CI sets it with
``export DEIXIS_TEST_POSTGRES=$(scripts/ci-postgres.sh)``). A fresh database is made and seeded
once per run, and two replicas with their own data directories (as two containers would have)
and that database's URL serve all the folder's tests.
"""

from __future__ import annotations

import os
import secrets
import uuid
from collections import Counter
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import Engine, make_url

from backend.bench.reliability import LiveServer
from backend.services.bootstrap import start_services
from backend.settings import Settings

POSTGRES_URL = os.environ.get("DEIXIS_TEST_POSTGRES")
ADMIN_TOKEN = "scaleout-" + secrets.token_urlsafe(16)

HERE = Path(__file__).resolve().parent
SKIP_REASON = ("scale-out tests need a PostgreSQL server: "
               "export DEIXIS_TEST_POSTGRES=$(scripts/ci-postgres.sh) and run them again")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Skip this folder's tests, saying how to enable them, when no PostgreSQL URL is set."""
    if POSTGRES_URL:
        return
    for item in items:
        if HERE in Path(item.path).resolve().parents:
            item.add_marker(pytest.mark.skip(reason=SKIP_REASON))


def database_url(name: str) -> str:
    """The URL of database ``name`` on the test PostgreSQL server."""
    assert POSTGRES_URL is not None
    return make_url(POSTGRES_URL).set(database=name).render_as_string(hide_password=False)


def postgres_admin(statement: str) -> None:
    """Run one statement (CREATE/DROP DATABASE) outside a transaction."""
    assert POSTGRES_URL is not None
    engine = create_engine(POSTGRES_URL, isolation_level="AUTOCOMMIT")
    with engine.connect() as connection:
        connection.execute(text(statement))
    engine.dispose()


def fresh_database() -> str:
    """Create a new, empty database; its name."""
    name = f"deixis_scaleout_{uuid.uuid4().hex[:10]}"
    postgres_admin(f"CREATE DATABASE {name}")
    return name


@pytest.fixture(scope="session")
def store_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A fresh database for this run, migrated and seeded (fixture source, first model)."""
    name = fresh_database()
    settings = Settings(
        data_dir=tmp_path_factory.mktemp("scaleout-seed"),
        database_url=database_url(name),
        seed_source="fixture",
        admin_token=ADMIN_TOKEN,
    )
    start_services(settings, say=lambda _m: None).close()
    yield database_url(name)
    postgres_admin(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")


@pytest.fixture(scope="session")
def store(store_url: str) -> Iterator[Engine]:
    """An engine on the run's database, for checking what the replicas stored."""
    engine = create_engine(store_url)
    yield engine
    engine.dispose()


@pytest.fixture(scope="session")
def two_replicas(tmp_path_factory: pytest.TempPathFactory, store_url: str
                 ) -> Iterator[list[LiveServer]]:
    """Replicas ``a`` and ``b`` on the run's database, each with its own data directory.

    Shared by the folder's tests (starting two servers costs seconds); every test checks only
    what it did itself, and the crash test restarts the replica it kills.
    """
    servers = []
    for name in ("a", "b"):
        data_dir = tmp_path_factory.mktemp(f"replica-{name}") / "data"
        data_dir.mkdir()
        servers.append(LiveServer(data_dir, ADMIN_TOKEN, database_url=store_url))
    try:
        with ThreadPoolExecutor(len(servers)) as pool:
            yield list(pool.map(LiveServer.start, servers))
    finally:
        for server in servers:
            server.stop()


@pytest.fixture
def stored_ids(store: Engine) -> Callable[[], Counter[str]]:
    """How many selection rows each client id has in the test's store, now."""

    def count() -> Counter[str]:
        with store.connect() as connection:
            rows = connection.execute(text("SELECT client_id FROM selections")).fetchall()
        return Counter(r[0] for r in rows)

    return count


@pytest.fixture
def scalar(store: Engine) -> Callable[[str], object]:
    """The single value a query returns from the test's store."""

    def value(query: str) -> object:
        with store.connect() as connection:
            return connection.execute(text(query)).scalar()

    return value



@pytest.fixture
def empty_database_url() -> Iterator[str]:
    """The URL of a new database with no tables (a first deployment)."""
    name = fresh_database()
    yield database_url(name)
    postgres_admin(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")
