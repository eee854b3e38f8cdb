"""The demo page: embeds a live viser view when one answers, explains when none does."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytestmark = pytest.mark.browser


@pytest.fixture
def viser_port(unused_port: int) -> Iterator[int]:
    """A real (empty) viser server on a free loopback port, as the live demo runs it."""
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=unused_port, verbose=False)
    try:
        yield unused_port
    finally:
        server.stop()


def test_demo_embeds_the_live_view_when_it_answers(
    page: Any, live_server: Any, viser_port: int, screenshot_dir: Path
) -> None:
    """With viser listening, the iframe points at the same host on the demo's port."""
    page.goto(f"{live_server.url}/demo?port={viser_port}")
    page.wait_for_selector("body[data-viewer='embedded']")
    assert page.get_attribute("#viewer", "src") == f"http://127.0.0.1:{viser_port}/"
    assert page.is_visible("#viewer")
    assert page.is_hidden("#viewer-note")
    assert page.locator("a[href='/']").count() >= 1, "the demo links back to the game"
    page.screenshot(path=str(screenshot_dir / "demo.png"))


def test_demo_explains_when_the_live_view_is_down(
    page: Any, live_server: Any, unused_port: int
) -> None:
    """With nothing on the port, no iframe is shown and a note says what to do."""
    page.goto(f"{live_server.url}/demo?port={unused_port}")
    page.wait_for_selector("body[data-viewer='unreachable']")
    assert page.is_hidden("#viewer")
    note = page.inner_text("#viewer-note")
    assert f"127.0.0.1:{unused_port}" in note and "not reachable" in note
