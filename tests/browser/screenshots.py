"""Take the README's screenshots of a running server (not a test; pytest does not collect it).

    make run    # in another terminal: the 28 seed environments, the admin token printed once
    .venv/bin/python tests/browser/screenshots.py --admin-token TOKEN [--url http://127.0.0.1:8000]

Writes docs/img/game.png (desktop, one object selected, the feedback of a first answer),
docs/img/game-phone.png (390 px wide) and docs/img/admin.png (after a retrain). It plays as a
player named "Ada" who answers with the model's most likely object, and it retrains the model:
use it on a demo or throwaway database, not one collecting real answers.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from playwright.sync_api import sync_playwright

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--no-first-run"]
OUT = Path(__file__).resolve().parents[2] / "docs" / "img"


def object_point(page: Any, task: dict[str, Any], object_id: str) -> tuple[float, float]:
    """Page coordinates of the mean of the object's outline vertices, as displayed now."""
    box = page.locator("#overlay").bounding_box()
    left, top, width, height = map(float, page.get_attribute("#stage", "data-view").split(","))
    outline = next(o["outline"] for o in task["objects"] if o["id"] == object_id)
    x = sum(p[0] for p in outline) / len(outline)
    y = sum(p[1] for p in outline) / len(outline)
    scale_x, scale_y = box["width"] / width, box["height"] / height
    return box["x"] + (x - left) * scale_x, box["y"] + (y - top) * scale_y


def likeliest(page: Any, url: str, task: dict[str, Any]) -> str:
    """The object the server's model finds likeliest for the task."""
    body = {"description": task["description"], "environment_id": task["environment_id"]}
    objects = page.request.post(url + "/identify", data=body).json()["objects"]
    return str(max(objects, key=lambda o: o["probability"])["id"])


def next_task_after(page: Any, action: Any) -> dict[str, Any]:
    """Run action and return the task the game fetched next, once it is on screen."""
    with page.expect_response(lambda r: r.url.endswith("/api/tasks/next")) as answer:
        action()
    task: dict[str, Any] = answer.value.json()
    page.wait_for_selector(f'#stage[data-task-id="{task["task_id"]}"][data-ready="true"]')
    return task


def game(browser: Any, url: str) -> None:
    """Answer one task, select the likeliest object of the next one, take the picture."""
    page = browser.new_page(viewport={"width": 1280, "height": 860})
    page.goto(url + "/")
    page.fill("#display-name", "Ada")
    task = next_task_after(page, lambda: page.click("#play"))
    page.mouse.click(*object_point(page, task, likeliest(page, url, task)))
    task = next_task_after(page, lambda: page.keyboard.press("Enter"))
    page.mouse.click(*object_point(page, task, likeliest(page, url, task)))
    page.mouse.move(0, 0)
    page.screenshot(path=str(OUT / "game.png"))
    page.close()


def phone(browser: Any, url: str) -> None:
    """The game at a phone's width, after one skipped task."""
    size = {"width": 390, "height": 844}
    context = browser.new_context(
        viewport=size, device_scale_factor=2, is_mobile=True, has_touch=True
    )
    page = context.new_page()
    page.goto(url + "/")
    next_task_after(page, lambda: page.click("#play-anonymous"))
    next_task_after(page, lambda: page.keyboard.press("s"))
    page.screenshot(path=str(OUT / "game-phone.png"), full_page=True)
    context.close()


def admin(browser: Any, url: str, token: str) -> None:
    """The admin page after a retrain."""
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    page.goto(url + "/admin")
    page.fill("#admin-token", token)
    page.click("#login-button")
    page.wait_for_selector("#dashboard:not([hidden])")
    page.click("#retrain")
    page.wait_for_selector("#notice:not([hidden])", timeout=600_000)
    page.screenshot(path=str(OUT / "admin.png"), full_page=True)
    page.close()


def main(argv: list[str] | None = None) -> int:
    """Take the three screenshots."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="the running server")
    parser.add_argument("--admin-token", required=True, help="the server's admin token")
    args = parser.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS
        )
        game(browser, args.url)
        phone(browser, args.url)
        admin(browser, args.url, args.admin_token)
        browser.close()
    print(f"wrote game.png, game-phone.png and admin.png to {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
