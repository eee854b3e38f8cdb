"""The live view in headless Chromium: type a relational description, see the probabilities, the
grasp."""

from __future__ import annotations

import io
import re
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from backend.identification.model import IdentificationModel
from sim.scene import parse_scene
from sim.viewer import DemoViewer, start_viewer

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT = {"width": 1280, "height": 800}
SCENE_SHARE = 0.6
SCENE = parse_scene(
    {
        "name": "browser_demo",
        "blocks": [
            {"id": "a", "color": "red", "size": [0.04, 0.04, 0.11], "position": [-0.12, 0.02]},
            {"id": "b", "color": "red", "size": [0.05, 0.05, 0.05], "position": [0.1, 0.1]},
            {"id": "c", "color": "blue", "size": [0.04, 0.04, 0.10], "position": [-0.22, 0.12]},
            {"id": "d", "color": "yellow", "size": [0.10, 0.045, 0.045], "position": [0.1, -0.1]},
            {"id": "e", "color": "green", "size": [0.05, 0.05, 0.05], "position": [-0.05, -0.15]},
        ],
    }
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture
def live_viewer(free_port: int, relational_model: IdentificationModel) -> Iterator[DemoViewer]:
    viewer = start_viewer("127.0.0.1", free_port, SCENE, relational_model, shadows=False)
    yield viewer
    viewer.close()
    viewer.server.stop()


def _scene_pixels(png: bytes) -> np.ndarray:
    """A page screenshot as RGB, cropped to the 3D view on the left (the GUI is on the right)."""
    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)
    return pixels[:, : int(pixels.shape[1] * SCENE_SHARE)]


def _wait_for_first_frame(viewer: DemoViewer, timeout: float = 90.0) -> None:
    """Viser registers a browser once its first rendered camera state arrives."""
    deadline = time.monotonic() + timeout
    while not viewer.server.get_clients():
        if time.monotonic() > deadline:
            raise AssertionError(f"the browser did not render a first frame within {timeout} s")
        time.sleep(0.2)


def _changed_share(before: np.ndarray, after: np.ndarray) -> float:
    """Share of the 3D view's pixels that changed clearly between two screenshots."""
    return float((np.abs(after - before).max(axis=2) > 40).mean())


def _wait_for_drawing(page, before: np.ndarray, path: Path, timeout: float = 90.0) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Screenshot until the drawing stops changing (labels' glyphs render a few frames late)."""
    deadline = time.monotonic() + timeout
    last = -1.0
    while True:
        after = _scene_pixels(page.screenshot(path=str(path)))
        share = _changed_share(before, after)
        if abs(share - last) < 0.0005 or time.monotonic() > deadline:
            return after
        last = share
        page.wait_for_timeout(1500)


def _hide_notifications(page) -> None:  # type: ignore[no-untyped-def]
    """Hide viser's "software WebGL" notice so that it does not cover the screenshot.

    (Clicking its close button waits for a stable layout, which takes many slow frames.)
    """
    page.add_style_tag(content=".mantine-Notification-root { display: none !important; }")


def test_describe_identify_and_screenshot(live_viewer: DemoViewer, test_output_dir: Path) -> None:
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is missing: install Debian's chromium to run the browser test")
    from playwright.sync_api import sync_playwright

    port = live_viewer.server.get_port()
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport=VIEWPORT)
            page.set_default_timeout(120_000)  # software WebGL on a busy 2-core machine
            page.goto(f"http://127.0.0.1:{port}/")
            # Viser's labels are not linked to their inputs: find the input in the label's row.
            row = page.locator("div:has(> div > p > label:text-is('Description'))")
            box = row.locator("input")
            box.wait_for()
            _hide_notifications(page)
            _wait_for_first_frame(live_viewer)
            before = _scene_pixels(page.screenshot())

            box.fill("wobbly red")
            page.get_by_role("button", name="Go").click()
            page.get_by_text("unknown symbol 'wobbly'").wait_for()
            assert live_viewer.runs_started == 0

            box.fill("red next_to blue")  # a relational description: a stands by blue c
            box.press("Enter")  # the form submits on Enter as on the button
            page.get_by_role("cell", name="0.", exact=False).first.wait_for()
            # Then the plan is drawn and the robot executes it in physics.
            outcome = re.compile(r"grasped|not grasped|grasp failed")
            page.get_by_text(outcome).wait_for(timeout=240_000)
            after = _wait_for_drawing(page, before, test_output_dir / "viewer-demo.png")
            # A second browser joining now sees the same state: GUI and scene are shared.
            # (The first page closes first: two pages rendering in software are too slow here.)
            page.close()
            second = browser.new_page(viewport=VIEWPORT)
            second.set_default_timeout(120_000)
            second.goto(f"http://127.0.0.1:{port}/")
            second.get_by_text("grasped a and held it", exact=False).wait_for()
            second.get_by_role("cell", name="0.", exact=False).first.wait_for()
        finally:
            browser.close()
    assert live_viewer.runs_started == 1
    result = live_viewer.last_run["result"]
    assert result.description == ("red", "next_to", "blue")
    assert result.perception_reused  # the robot looked at the table when the view started
    assert _changed_share(before, after) > 0.003, "the probabilities and the grasp are not drawn"
    status = live_viewer.status.content
    assert "grasped **a** and held it" in status, status
    assert {"/plan/path", "/plan/grasp"} <= {n.name for n in live_viewer._overlay}
    lifted = live_viewer.block_nodes["a"].position[2] - SCENE.block("a").size[2] / 2
    assert lifted > 0.05, f"the view shows block a only {lifted:.3f} m above the table"
    robot_pixels = np.all(after < 40, axis=2).mean()  # the PR2 is the only black thing
    assert robot_pixels > 0.02, f"the robot covers only {robot_pixels:.1%} of the view"
