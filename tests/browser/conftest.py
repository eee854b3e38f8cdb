"""Browser tests: the real backend (uvicorn, temporary SQLite, the small fixture seed) driven
through Debian's Chromium by Playwright. Never downloads a browser."""

from __future__ import annotations

import json
import socket
import threading
import time
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
ADMIN_TOKEN = "browser-test-admin-token"
PLAYER_GOAL = 12
STARTUP_TIMEOUT_S = 120.0

pytestmark = pytest.mark.browser


def free_port() -> int:
    """A TCP port on loopback that nothing listens on right now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@dataclass
class LiveServer:
    """The backend running in a background thread."""

    url: str
    settings: Any
    #: The FastAPI app (``app.state.services``: registry, catalogue, session factory).
    app: Any = None

    def get_json(self, path: str) -> Any:
        """GET a JSON route of the server (outside the browser)."""
        with urllib.request.urlopen(self.url + path, timeout=10) as response:
            return json.load(response)

    def session(self) -> Any:
        """A SQLAlchemy session on the server's database (close it after use)."""
        from annotation_db.session import make_engine, make_session_factory

        engine = make_engine(self.settings.resolved_database_url)
        return make_session_factory(engine)()


def _wait_until_healthy(url: str, thread: threading.Thread) -> None:
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while time.monotonic() < deadline:
        if not thread.is_alive():
            raise RuntimeError("the backend thread exited during start-up; see the log above")
        try:
            with urllib.request.urlopen(url + "/health", timeout=2) as response:
                if response.status == 200:
                    return
        except OSError:
            time.sleep(0.2)
    raise RuntimeError(f"the backend did not answer /health within {STARTUP_TIMEOUT_S:.0f} s")


def serve_in_thread(data_dir: Path, name: str, **overrides: Any) -> Iterator[LiveServer]:
    """The real app under uvicorn in a thread on a free loopback port, seeded with the
    backend's small fixture bundle; ``overrides`` are Settings fields."""
    import uvicorn

    from backend.api.main import create_app
    from backend.settings import Settings

    fields: dict[str, Any] = {
        "data_dir": data_dir,
        "database_url": f"sqlite:///{data_dir / 'deixis.db'}",
        "admin_token": ADMIN_TOKEN,
        "seed_source": "fixture",
        "gold_share": 0.0,
        **overrides,
    }
    settings = Settings(**fields)
    port = free_port()
    app = create_app(settings)
    config = uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name=name, daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"
    try:
        _wait_until_healthy(url, thread)
        yield LiveServer(url, settings, app)
    finally:
        server.should_exit = True
        thread.join(timeout=15)


@pytest.fixture(scope="session")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    """The real app on a free loopback port, seeded with the backend's small fixture bundle."""
    yield from serve_in_thread(
        tmp_path_factory.mktemp("browser-data"),
        "browser-test-backend",
        player_goal=PLAYER_GOAL,
        describe_every=0,  # these tests play identify rounds; test_describe_round.py has its own
    )


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """Headless Debian Chromium; the tests skip (saying why) only where it is not installed.

    Module scope: Playwright's sync API runs an event loop on the main thread while it is
    open, so it must be closed before other test folders start their own.
    """
    if not CHROMIUM.exists():
        pytest.skip(
            f"{CHROMIUM} is missing: install Debian's chromium package "
            "(scripts/install-system-deps.sh does) to run the browser tests"
        )
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


@pytest.fixture
def context(browser: Any) -> Iterator[Any]:
    """A fresh browser profile (empty localStorage) at a desktop size."""
    ctx = browser.new_context(viewport={"width": 1280, "height": 900})
    ctx.set_default_timeout(15_000)
    yield ctx
    ctx.close()


@pytest.fixture
def page(context: Any) -> Any:
    """A page that fails the test on any uncaught JavaScript error."""
    errors: list[str] = []
    tab = context.new_page()
    tab.on("pageerror", lambda error: errors.append(str(error)))
    yield tab
    assert not errors, f"JavaScript errors on the page: {errors}"


@pytest.fixture(scope="session")
def screenshot_dir(test_output_dir: Path) -> Path:
    """Where the browser tests put their screenshots (./test-output/browser)."""
    path = test_output_dir / "browser"
    path.mkdir(exist_ok=True)
    return path


@pytest.fixture
def unused_port() -> int:
    """A loopback port nothing listens on."""
    return free_port()
