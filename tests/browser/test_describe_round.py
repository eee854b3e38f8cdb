"""The describe round in real Chromium: every 3rd round the player describes the outlined
object with word chips (relation words included, when the serving model has them), submits and
sees which object the model thinks is meant."""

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


RELATION_LABELS = {"next_to": "next to", "left_of": "left of", "right_of": "right of",
                   "behind": "behind", "in_front_of": "in front of", "on": "on"}


def serve_model(server: Any, relational: bool) -> None:
    """Make the running server serve a freshly fitted plain or relational model."""
    from tests.browser.served_models import fit_model, serve

    services = server.app.state.services
    version = serve(services.factory, fit_model(services.factory, relational), "browser")
    services.registry.load_active(services.factory)
    assert services.registry.version == version


@pytest.fixture(scope="module")
def describe_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """The real app with describe rounds on (every 3rd round), like conftest's live_server,
    serving a model with parameters for every relation."""
    from tests.browser.conftest import serve_in_thread

    for server in serve_in_thread(
        tmp_path_factory.mktemp("describe-data"),
        "describe-test-backend",
        describe_every=DESCRIBE_EVERY,
    ):
        serve_model(server, relational=True)
        yield server


def play_until_describe_round(page: Any, server: Any, tap: bool = False) -> dict[str, Any]:
    """Join, skip identification tasks until the describe round; return its task."""
    # The game reads describe_every when the page loads: wait for it before counting rounds.
    with page.expect_response(lambda r: r.url.endswith("/api/describe-tasks/config")):
        page.goto(server.url + "/")
    with page.expect_response(lambda r: r.url.endswith("/api/tasks/next")) as following:
        page.click("#play-anonymous")
    for round_number in range(2, DESCRIBE_EVERY + 1):
        # This task on screen, not the last one's stage still marked ready.
        shown = following.value.json()["task_id"]
        page.wait_for_selector(f'#stage[data-task-id="{shown}"][data-ready="true"]')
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


def relation_chip(page: Any, word: str) -> Any:
    """The chip of a relation word."""
    return page.locator(f'#describe-relations .chip[data-word="{word}"]')


def stored_descriptions(server: Any) -> list[Any]:
    from annotation_db.models import HumanDescription

    with server.session() as session:
        rows = list(session.scalars(select(HumanDescription).order_by(HumanDescription.id)))
        session.expunge_all()
    return rows


def test_build_a_relational_description_with_the_chips(
    page: Any, describe_server: Any, screenshot_dir: Path
) -> None:
    task = play_until_describe_round(page, describe_server)
    assert task["relations"] == list(RELATION_LABELS)
    assert page.is_visible("#describe-relation-group")
    labels = page.locator("#describe-relations .chip").all_inner_texts()
    assert labels == list(RELATION_LABELS.values()), "relations read as words, in their own group"
    assert page.locator("#describe-chips .chip").all_inner_texts() == task["lexicon"]

    chip(page, "red").click()
    relation_chip(page, "next_to").click()
    assert page.inner_text("#describe-words") == "red next to"
    assert relation_chip(page, "next_to").get_attribute("aria-pressed") == "true"
    assert page.is_disabled('#describe-relations .chip[data-word="left_of"]'), "one relation only"
    assert chip(page, "red").get_attribute("aria-pressed") == "false", "now building the landmark"
    assert "used" in chip(page, "red").get_attribute("class"), "red is in the sentence still"
    assert "the one yours is next to" in page.inner_text("#describe-hint")

    # Sent without the landmark's words: the server refuses, says why, and stores nothing.
    before = len(stored_descriptions(describe_server))
    with page.expect_response(lambda r: r.url.endswith("/api/descriptions")) as refused:
        page.click("#describe-submit")
    assert refused.value.status == 422
    page.wait_for_selector("#error:not([hidden])")
    assert "the relation 'next_to' needs landmark words after it" in page.inner_text("#error")
    assert len(stored_descriptions(describe_server)) == before
    assert page.is_hidden("#describe-feedback")

    chip(page, "big").click()
    chip(page, "blue").click()
    assert page.inner_text("#describe-words") == "red next to big blue"
    assert page.is_hidden("#error"), "a new click clears the refusal"
    page.click('#describe-words .token[data-word="big"]')  # a word of the sentence removes it
    assert page.inner_text("#describe-words") == "red next to blue"
    stage = page.locator("#describe-stage")
    assert (stage.get_attribute("data-relation"), stage.get_attribute("data-landmark")) == (
        "next_to", "blue"
    )
    assert page.inner_text("#describe-hint") == ""
    page.screenshot(path=str(screenshot_dir / "describe-relational.png"))

    with page.expect_response(lambda r: r.url.endswith("/api/descriptions")) as answer:
        page.click("#describe-submit")
    assert answer.value.status == 201
    posted = json.loads(answer.value.request.post_data)
    assert posted["symbols"] == ["red", "next_to", "blue"], "the stored words are the lexicon's"
    page.wait_for_selector("#describe-feedback:not([hidden])")
    rows = [r for r in stored_descriptions(describe_server) if r.client_id == posted["client_id"]]
    assert [(r.target, r.symbols, r.task_id) for r in rows] == [
        (task["target"]["id"], ["red", "next_to", "blue"], answer.value.json()["task_id"])
    ]
    assert describe_server.app.state.services.catalog.tasks[rows[0].task_id].description == (
        "red next_to blue"
    )


def test_an_identify_round_on_a_relational_description_reads_naturally(
    page: Any, describe_server: Any
) -> None:
    """Another player identifies a relational description; it shows as "on green"."""
    from annotation_db.models import Task

    api, url = page.request, describe_server.url
    author = {"X-Player-Token": api.post(url + "/api/players", data={}).json()["token"]}
    task = api.get(url + "/api/describe-tasks/next", headers=author).json()
    made = api.post(url + "/api/descriptions", headers=author, data={
        "environment_id": task["environment_id"], "target": task["target"]["id"],
        "symbols": ["white", "in_front_of", "green"], "client_id": "identify-relational-1"}).json()
    reader = api.post(url + "/api/players", data={"display_name": "Reader"}).json()
    with describe_server.session() as session:
        others = [t for t in session.scalars(select(Task.id)) if t != made["task_id"]]
    for n, task_id in enumerate(others):  # the reader has seen every other task already
        skip = {"task_id": task_id, "outcome": "skip", "client_id": f"identify-skip-{n:04d}"}
        assert api.post(url + "/api/selections", data=skip,
                        headers={"X-Player-Token": reader["token"]}).status == 201
    page.goto(url + "/")
    page.evaluate("player => localStorage.setItem('deixis.player', JSON.stringify(player))", reader)
    page.reload()
    with page.expect_response(lambda r: r.url.endswith("/api/tasks/next")) as served:
        page.click("#continue")
    assert served.value.json()["description"] == "white in_front_of green"
    page.wait_for_selector('#play-area:not([hidden]) #stage[data-ready="true"]')
    assert page.inner_text("#description") == "white in front of green"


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


def test_admin_export_and_import_carry_the_human_descriptions(
    page: Any, describe_server: Any, tmp_path: Path
) -> None:
    """The admin page's JSON Lines export has the players' descriptions (the relational one
    included); importing the file again stores nothing and says so."""
    page.goto(describe_server.url + "/admin")
    page.fill("#admin-token", describe_server.settings.admin_token)
    page.click("#login-button")
    page.wait_for_selector("#dashboard:not([hidden])")
    with page.expect_download() as download:
        page.click("#export-jsonl")
    path = tmp_path / "export.jsonl"
    download.value.save_as(path)
    lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    described = [line for line in lines if line["kind"] == "human_description"]
    stored = stored_descriptions(describe_server)
    assert [d["client_id"] for d in described] == [r.client_id for r in stored]
    assert ["red", "next_to", "blue"] in [d["symbols"] for d in described]

    page.set_input_files("#import-file", str(path))
    with page.expect_response(lambda r: r.url.endswith("/api/admin/import")) as answer:
        page.click("#import-button")
    assert answer.value.status == 200
    page.wait_for_selector("#import-result:has-text('skipped')")
    assert page.inner_text("#import-result") == (
        f"Imported 0 selection(s) and 0 human description(s); skipped "
        f"{len(lines) - len(described)} selection(s) and {len(described)} description(s) "
        "already present."
    )
    assert len(stored_descriptions(describe_server)) == len(stored)


def test_a_plain_model_offers_no_relation_chips(page: Any, describe_server: Any) -> None:
    serve_model(describe_server, relational=False)
    try:
        task = play_until_describe_round(page, describe_server)
        assert task["relations"] == []
        assert page.is_hidden("#describe-relation-group")
        assert page.locator("#describe-relations .chip").count() == 0
        assert page.locator("#describe-chips .chip").all_inner_texts() == task["lexicon"]
    finally:
        serve_model(describe_server, relational=True)
