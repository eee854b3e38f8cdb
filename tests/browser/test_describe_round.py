"""The describe round in real Chromium: every 3rd round the player describes the outlined
object with word chips, submits and sees which object the model thinks is meant."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import select

pytestmark = pytest.mark.browser
DESCRIBE_EVERY = 3


@pytest.fixture(scope="module")
def describe_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """The real app with describe rounds on (every 3rd round), like conftest's live_server."""
    from tests.browser.conftest import serve_in_thread

    yield from serve_in_thread(
        tmp_path_factory.mktemp("describe-data"),
        "describe-test-backend",
        describe_every=DESCRIBE_EVERY,
    )


def play_until_describe_round(page: Any, server: Any, tap: bool = False) -> dict[str, Any]:
    """Join, skip identification tasks until the describe round; return its task."""
    page.goto(server.url + "/")
    with page.expect_response(lambda r: r.url.endswith("/api/tasks/next")):
        page.click("#play-anonymous")
    for round_number in range(2, DESCRIBE_EVERY + 1):
        page.wait_for_selector('#stage[data-ready="true"]')
        describe = round_number == DESCRIBE_EVERY
        expected = "/api/describe-tasks/next" if describe else "/api/tasks/next"
        with page.expect_response(lambda r, e=expected: r.url.endswith(e)) as following:
            page.tap("#skip") if tap else page.click("#skip")
    task = following.value.json()
    page.wait_for_selector('#describe-area:not([hidden]) #describe-stage[data-ready="true"]')
    return task


def chip(page: Any, word: str) -> Any:
    """The chip of a lexicon word."""
    return page.locator(f'#describe-chips .chip[data-word="{word}"]')


def test_describe_two_words_submit_and_see_the_models_reading(
    page: Any, describe_server: Any, screenshot_dir: Path
) -> None:
    task = play_until_describe_round(page, describe_server)
    assert page.is_hidden("#play-area")
    assert page.get_attribute("#describe-stage", "data-target") == task["target"]["id"]
    chips = page.locator("#describe-chips .chip")
    assert chips.all_inner_texts() == task["lexicon"]
    assert page.is_disabled("#describe-submit"), "nothing to send before a word is chosen"
    first, second, third = task["lexicon"][0], task["lexicon"][4], task["lexicon"][2]
    chip(page, first).click()
    chip(page, third).click()
    chip(page, third).click()  # a second click removes the word
    chip(page, second).click()
    assert page.inner_text("#describe-words") == f"{first} {second}"
    assert chip(page, first).get_attribute("aria-pressed") == "true"
    assert chip(page, third).get_attribute("aria-pressed") == "false"
    page.screenshot(path=str(screenshot_dir / "describe-round.png"))

    with page.expect_response(lambda r: r.url.endswith("/api/descriptions")) as answer:
        page.click("#describe-submit")
    posted = json.loads(answer.value.request.post_data)
    body = answer.value.json()
    assert answer.value.status == 201
    assert posted["symbols"] == [first, second]
    assert (posted["environment_id"], posted["target"]) == (
        task["environment_id"], task["target"]["id"]
    )
    page.wait_for_selector("#describe-feedback:not([hidden])")
    picked = body["model_says"]["object_id"]
    assert page.get_attribute("#describe-stage", "data-model-says") == picked
    verdict = page.inner_text("#describe-verdict")
    assert f"{round(body['model_says']['probability'] * 100)} % sure" in verdict
    assert ("your object" in verdict) == (picked == task["target"]["id"])
    assert page.is_disabled(f'#describe-chips .chip[data-word="{first}"]'), "no edits after sending"
    page.screenshot(path=str(screenshot_dir / "describe-feedback.png"))

    from annotation_db.models import HumanDescription

    with describe_server.session() as session:
        rows = list(session.scalars(
            select(HumanDescription).where(HumanDescription.client_id == posted["client_id"])
        ))
    assert [(r.target, r.symbols, r.task_id) for r in rows] == [
        (task["target"]["id"], [first, second], body["task_id"])
    ]
    with page.expect_response(lambda r: r.url.endswith("/api/tasks/next")) as following:
        page.click("#describe-next")
    assert following.value.json()["task_id"] != body["task_id"], "never the author's own task"
    page.wait_for_selector('#play-area:not([hidden]) #stage[data-ready="true"]')


def test_describe_round_at_phone_width_with_touch(
    browser: Any, describe_server: Any, screenshot_dir: Path
) -> None:
    context = browser.new_context(
        viewport={"width": 390, "height": 844}, is_mobile=True, has_touch=True
    )
    context.set_default_timeout(15_000)
    page = context.new_page()
    try:
        task = play_until_describe_round(page, describe_server, tap=True)
        word = task["lexicon"][1]
        chip(page, word).tap()
        assert page.inner_text("#describe-words") == word
        widths = page.evaluate("[document.documentElement.scrollWidth, window.innerWidth]")
        assert widths[0] <= widths[1], f"the page scrolls sideways at phone width: {widths}"
        stage = page.locator("#describe-stage").bounding_box()
        assert stage["width"] <= 390 and stage["height"] > 100
        for locator in (chip(page, word), page.locator("#describe-submit")):
            box = locator.bounding_box()
            assert box["height"] >= 36, "touch targets are at least 36 px high"
        page.screenshot(path=str(screenshot_dir / "describe-phone.png"))
        with page.expect_response(lambda r: r.url.endswith("/api/descriptions")) as answer:
            page.tap("#describe-submit")
        assert answer.value.status == 201
        page.wait_for_selector("#describe-feedback:not([hidden])")
        overlay = page.locator("#describe-overlay").bounding_box()
        assert np.isclose(overlay["width"], stage["width"], atol=1)
    finally:
        context.close()


def test_admin_page_shows_how_often_descriptions_were_identified(
    page: Any, describe_server: Any, screenshot_dir: Path
) -> None:
    api = page.request
    author = api.post(describe_server.url + "/api/players", data={}).json()["token"]
    reader = api.post(describe_server.url + "/api/players", data={}).json()["token"]
    task = api.get(
        describe_server.url + "/api/describe-tasks/next", headers={"X-Player-Token": author}
    ).json()
    words = [task["lexicon"][1], task["lexicon"][3], task["lexicon"][12]]
    made = api.post(describe_server.url + "/api/descriptions", headers={"X-Player-Token": author},
                    data={"environment_id": task["environment_id"], "target": task["target"]["id"],
                          "symbols": words, "client_id": "admin-table-test-1"}).json()
    answer = {"task_id": made["task_id"], "outcome": "selected",
              "selected": [task["target"]["id"]], "client_id": "admin-table-test-2"}
    posted = api.post(describe_server.url + "/api/selections",
                      headers={"X-Player-Token": reader}, data=answer)
    assert posted.status == 201

    page.goto(describe_server.url + "/admin")
    page.fill("#admin-token", describe_server.settings.admin_token)
    page.click("#login-button")
    page.wait_for_selector("#describe-round-table table")
    headers = page.locator("#describe-round-table th").all_inner_texts()
    assert headers[:4] == ["environment", "written by", "target", "description"]
    rows = page.locator("#describe-round-table tbody tr")
    texts = [row.split("\t") for row in rows.all_inner_texts()]
    ours = [t for t in texts if t[1] == "a player" and t[2] == task["target"]["id"]
            and set(t[3].split()) == set(words)]
    assert ours and ours[0][4:] == ["1", "1", "100.0 %"]
    assert any(t[1] == "the model" for t in texts), "generated descriptions are listed too"
    page.locator("#describe-round").screenshot(path=str(screenshot_dir / "admin-describe.png"))
