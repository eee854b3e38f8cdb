"""The game in real Chromium: select, undo, submit, feedback, keys, retries, touch, phone width."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import select

FLOOR = 0.005  # the paper's target floor, restated here so the test checks the stored targets

pytestmark = pytest.mark.browser


def vertex_mean(outline: list[list[float]]) -> tuple[float, float]:
    """The mean of an outline's vertices (inside the fixture's convex blocks)."""
    points = np.asarray(outline, dtype=float)
    return float(points[:, 0].mean()), float(points[:, 1].mean())


def start_playing(page: Any, server: Any, name: str | None) -> dict[str, Any]:
    """Open the game, join (named or anonymous), return the first task as the server sent it."""
    page.goto(server.url + "/")
    with page.expect_response(lambda r: r.url.endswith("/api/tasks/next")) as first:
        if name is None:
            page.click("#play-anonymous")
        else:
            page.fill("#display-name", name)
            page.click("#play")
    task = first.value.json()
    wait_for_task(page, task["task_id"])
    return task


def wait_for_task(page: Any, task_id: int) -> None:
    """Wait until the task is on screen with its image loaded (clicks work from then on)."""
    page.wait_for_selector(f'#stage[data-task-id="{task_id}"][data-ready="true"]')


def object_point(page: Any, task: dict[str, Any], object_id: str) -> tuple[float, float]:
    """Page coordinates of a point inside the object's outline, as displayed now (the stage
    shows the part of the image named by its data-view: x, y, width, height in image pixels)."""
    box = page.locator("#overlay").bounding_box()
    left, top, width, height = map(float, page.get_attribute("#stage", "data-view").split(","))
    outline = next(o["outline"] for o in task["objects"] if o["id"] == object_id)
    x, y = vertex_mean(outline)
    return (
        box["x"] + (x - left) * box["width"] / width,
        box["y"] + (y - top) * box["height"] / height,
    )


def click_object(page: Any, task: dict[str, Any], object_id: str) -> None:
    """Click (mouse) the object with this id."""
    page.mouse.click(*object_point(page, task, object_id))


def selected_ids(page: Any) -> list[str]:
    """The ids the game has selected, in click order."""
    value = page.get_attribute("#stage", "data-selected") or ""
    return [part for part in value.split(",") if part]


def submit_and_next(page: Any, action: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run action (a click or key press) that submits; return (the POST body, the next task)."""
    with (
        page.expect_request(lambda r: r.url.endswith("/api/selections")) as posted,
        page.expect_response(lambda r: r.url.endswith("/api/tasks/next")) as following,
    ):
        action()
    body = json.loads(posted.value.post_data)
    task = following.value.json()
    wait_for_task(page, task["task_id"])
    return body, task


def player_of(page: Any) -> dict[str, Any]:
    """The player the page keeps in localStorage."""
    return json.loads(page.evaluate("localStorage.getItem('deixis.player')"))


def stored_selections(server: Any, player_id: str) -> list[Any]:
    """The player's stored selections, oldest first."""
    from annotation_db.models import Selection

    with server.session() as session:
        query = select(Selection).where(Selection.player_id == player_id).order_by(Selection.id)
        return list(session.scalars(query))


def test_select_two_undo_one_submit_shows_feedback_and_stores_target(
    page: Any, live_server: Any, screenshot_dir: Path
) -> None:
    """A named player clicks two objects, undoes one, submits; the next task and feedback show."""
    task = start_playing(page, live_server, "Ada")
    assert page.inner_text("#description") == task["description"]
    assert page.is_hidden("#feedback"), "feedback must not show before the first submit"
    first, second = task["objects"][0]["id"], task["objects"][1]["id"]
    click_object(page, task, first)
    click_object(page, task, second)
    assert selected_ids(page) == [first, second]
    assert page.inner_text("#selection-status") == "2 objects selected."
    page.screenshot(path=str(screenshot_dir / "game-two-selected.png"))
    page.click("#undo")
    assert selected_ids(page) == [first]

    body, next_task = submit_and_next(page, lambda: page.click("#submit"))

    assert body["task_id"] == task["task_id"]
    assert (body["outcome"], body["selected"]) == ("selected", [first])
    assert next_task["task_id"] != task["task_id"]
    assert selected_ids(page) == [], "a new task starts with nothing selected"
    page.wait_for_selector("#feedback:not([hidden])")
    assert page.inner_text("#feedback-description") == task["description"]
    assert page.inner_text("#feedback-you") == "You chose 1 object (pink)"
    assert page.inner_text("#feedback-model").startswith("The model's guess")
    assert page.inner_text("#progress-text").startswith(f"1 of {next_task['progress']['goal']}")
    page.screenshot(path=str(screenshot_dir / "game-feedback.png"))
    click_object(page, next_task, next_task["objects"][0]["id"])
    assert selected_ids(page) == [next_task["objects"][0]["id"]]
    page.screenshot(path=str(screenshot_dir / "game.png"))  # the README's picture

    rows = stored_selections(live_server, player_of(page)["player_id"])
    assert [(r.task_id, r.outcome, r.selected, r.client_id) for r in rows] == [
        (task["task_id"], "selected", [first], body["client_id"])
    ]
    from annotation_db.training import selection_target

    n = len(task["objects"])
    expected = [1 - FLOOR * (n - 1) if o["id"] == first else FLOOR for o in task["objects"]]
    with live_server.session() as session:
        target = selection_target(session, rows[0].id)
    assert np.allclose(target, expected)


def test_keyboard_shortcuts(page: Any, live_server: Any) -> None:
    """Enter needs a selection; Backspace/Z undo; Space submits; N is "none"; S skips;
    Enter on a button focused with the keyboard activates that button."""
    task = start_playing(page, live_server, None)
    posts: list[str] = []
    page.on("request", lambda r: posts.append(r.url) if r.url.endswith("/api/selections") else None)
    page.keyboard.press("Enter")
    page.wait_for_selector("#notice:not([hidden])")
    assert "Click at least one object" in page.inner_text("#notice")
    assert posts == [], "Enter with nothing selected must not submit"

    a, b = task["objects"][0]["id"], task["objects"][1]["id"]
    click_object(page, task, a)
    click_object(page, task, b)
    page.keyboard.press("Backspace")
    assert selected_ids(page) == [a]
    click_object(page, task, a)  # a second click deselects
    assert selected_ids(page) == []
    page.keyboard.press("z")  # undo the deselect
    assert selected_ids(page) == [a]
    spaced, task2 = submit_and_next(page, lambda: page.keyboard.press(" "))
    none, task3 = submit_and_next(page, lambda: page.keyboard.press("n"))
    skipped, task4 = submit_and_next(page, lambda: page.keyboard.press("S"))
    click_object(page, task4, task4["objects"][0]["id"])
    page.focus("#none")  # reached with Tab: Enter activates the focused button, not "submit"
    focused, _ = submit_and_next(page, lambda: page.keyboard.press("Enter"))

    assert (spaced["outcome"], spaced["selected"]) == ("selected", [a])
    assert (none["task_id"], none["outcome"], none["selected"]) == (task2["task_id"], "none", [])
    assert (skipped["task_id"], skipped["outcome"]) == (task3["task_id"], "skip")
    assert (focused["task_id"], focused["outcome"]) == (task4["task_id"], "none")
    assert page.inner_text("#feedback-you") == "You said no object fits"
    bodies = (spaced, none, skipped, focused)
    assert len({b["client_id"] for b in bodies}) == 4, "every submit gets a fresh client id"
    rows = stored_selections(live_server, player_of(page)["player_id"])
    assert [(r.task_id, r.outcome) for r in rows] == [
        (task["task_id"], "selected"),
        (task2["task_id"], "none"),
        (task3["task_id"], "skip"),
        (task4["task_id"], "none"),
    ]


def test_lost_response_is_retried_with_the_same_client_id_and_stored_once(
    page: Any, live_server: Any
) -> None:
    """The first submit reaches the server but its answer is lost; the retry is deduplicated."""
    task = start_playing(page, live_server, "Retry")
    sent: list[dict[str, Any]] = []

    def lose_first_response(route: Any) -> None:
        sent.append(json.loads(route.request.post_data))
        if len(sent) == 1:
            route.fetch()  # the server stores it...
            route.abort("connectionreset")  # ...but the browser never hears back
        else:
            route.continue_()

    page.route("**/api/selections", lose_first_response)
    click_object(page, task, task["objects"][0]["id"])
    _, next_task = submit_and_next(page, lambda: page.keyboard.press("Enter"))

    assert len(sent) == 2
    assert sent[0] == sent[1], "the retry must resend the same body, client id included"
    rows = stored_selections(live_server, player_of(page)["player_id"])
    assert [(r.task_id, r.client_id) for r in rows] == [(task["task_id"], sent[0]["client_id"])]
    assert next_task["task_id"] != task["task_id"]


def test_display_name_is_shown_as_text_not_html(page: Any, live_server: Any) -> None:
    """A name full of markup comes back on the start screen as literal text."""
    name = '<img src=x onerror="window.pwned=1">Bo'
    start_playing(page, live_server, name)
    page.reload()
    page.wait_for_selector("#returning:not([hidden])")
    assert page.inner_text("#returning-name") == player_of(page)["display_name"]
    assert "<img" in page.inner_text("#returning-name")
    assert page.locator("#returning-name img").count() == 0
    assert page.evaluate("window.pwned") is None


def test_phone_width_touch(browser: Any, live_server: Any, screenshot_dir: Path) -> None:
    """At 390 px wide with touch, a tap selects, nothing overflows sideways, submit works;
    held sideways (844 x 390), the image and the buttons fit without scrolling."""
    phone = {"width": 390, "height": 844}
    context = browser.new_context(
        viewport=phone, device_scale_factor=2, is_mobile=True, has_touch=True
    )
    try:
        page = context.new_page()
        task = start_playing(page, live_server, "Phone")
        first = task["objects"][0]["id"]
        page.touchscreen.tap(*object_point(page, task, first))
        assert selected_ids(page) == [first]
        width = page.evaluate("document.documentElement.scrollWidth")
        assert width <= 390, f"the page is {width} px wide at a 390 px viewport"
        box = page.locator("#stage").bounding_box()
        assert box["x"] >= 0 and box["x"] + box["width"] <= 390
        assert box["width"] >= 340, f"the image is only {box['width']} px wide on a phone"
        page.screenshot(path=str(screenshot_dir / "game-phone-selected.png"))
        _, next_task = submit_and_next(page, lambda: page.tap("#submit"))
        page.wait_for_selector("#feedback:not([hidden])")
        page.screenshot(path=str(screenshot_dir / "game-phone-feedback.png"), full_page=True)
        assert next_task["task_id"] != task["task_id"]

        page.set_viewport_size({"width": 844, "height": 390})  # the phone held sideways
        stage = page.locator("#stage").bounding_box()
        assert stage["width"] >= 300, f"the image is only {stage['width']} px wide sideways"
        for control in ("#stage", "#submit", "#skip"):
            box = page.locator(control).bounding_box()
            assert box["y"] + box["height"] <= 390, f"{control} is below the fold sideways"
        page.screenshot(path=str(screenshot_dir / "game-phone-landscape.png"))
    finally:
        context.close()


def test_start_page_links_to_the_demo(page: Any, live_server: Any) -> None:
    """The start screen offers the robot demo."""
    page.goto(live_server.url + "/")
    page.click("#start a[href='/demo']")
    page.wait_for_url(live_server.url + "/demo")
    assert page.locator("iframe#viewer").count() == 1


def test_an_unknown_stored_token_returns_to_the_start_screen(page: Any, live_server: Any) -> None:
    """A stored token the server does not know: Continue leads back to the name form."""
    page.goto(live_server.url + "/")
    stale = {"player_id": "gone", "token": "not-a-token-the-server-issued", "display_name": "Old"}
    page.evaluate("(p) => localStorage.setItem('deixis.player', JSON.stringify(p))", stale)
    page.reload()
    assert page.inner_text("#returning-name") == "Old"
    with page.expect_response(lambda r: r.url.endswith("/api/tasks/next")) as answer:
        page.click("#continue")
    assert answer.value.status == 401
    page.wait_for_selector("#join:not([hidden])")
    assert "no longer valid" in page.inner_text("#error")
    assert page.evaluate("localStorage.getItem('deixis.player')") is None
