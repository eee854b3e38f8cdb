"""The admin page in Chromium: token login, statistics, retraining with progress, export,
generated descriptions as tasks."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytestmark = pytest.mark.browser


def sign_in(page: Any, server: Any, token: str) -> None:
    """Open /admin and submit the token."""
    page.goto(server.url + "/admin")
    page.fill("#admin-token", token)
    page.click("#login-button")


def test_wrong_token_is_refused_and_the_right_one_kept_for_the_tab(
    page: Any, live_server: Any
) -> None:
    """A wrong token is refused with a reason; the right one opens the dashboard, even on reload."""
    sign_in(page, live_server, "not-the-token")
    page.wait_for_selector("#error:not([hidden])")
    assert "refused" in page.inner_text("#error")
    assert page.is_hidden("#dashboard")
    assert page.evaluate("sessionStorage.getItem('deixis.adminToken')") is None

    sign_in(page, live_server, live_server.settings.admin_token)
    page.wait_for_selector("#dashboard:not([hidden])")
    page.reload()
    page.wait_for_selector("#dashboard:not([hidden])")
    assert page.is_hidden("#login")


def test_retrain_changes_the_model_version(
    page: Any, live_server: Any, screenshot_dir: Path
) -> None:
    """Retrain: the progress bar runs to done and the new version is active everywhere."""
    before = live_server.get_json("/health")["model_version"]
    sign_in(page, live_server, live_server.settings.admin_token)
    page.wait_for_selector("#dashboard:not([hidden])")
    assert page.inner_text("#active-version") == (before or "none")
    n_versions = page.locator("#models-table tbody tr").count()

    page.click("#retrain")
    page.wait_for_selector("#job:not([hidden])")
    page.wait_for_selector("#job[data-state='done']", timeout=120_000)
    page.wait_for_selector("#notice:not([hidden])")

    after = live_server.get_json("/health")["model_version"]
    assert after and after != before
    assert page.inner_text("#active-version") == after
    assert f"model {after} is now active" in page.inner_text("#notice")
    assert page.locator("#models-table tbody tr").count() == n_versions + 1
    assert page.locator("#job-bar").evaluate("bar => bar.style.width") == "100%"
    page.screenshot(path=str(screenshot_dir / "admin.png"), full_page=True)


def test_export_then_import_the_same_file_skips_every_row(
    page: Any, live_server: Any, tmp_path: Path
) -> None:
    """JSON Lines export downloads every selection; importing it again adds none."""
    sign_in(page, live_server, live_server.settings.admin_token)
    page.wait_for_selector("#dashboard:not([hidden])")
    with page.expect_download() as download:
        page.click("#export-jsonl")
    path = tmp_path / "export.jsonl"
    download.value.save_as(path)
    lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    assert lines, "the fixture's synthetic selections are exported"
    assert all("client_id" in row for row in lines)

    page.set_input_files("#import-file", str(path))
    with page.expect_response(lambda r: r.url.endswith("/api/admin/import")) as answer:
        page.click("#import-button")
    assert answer.value.status == 200
    page.wait_for_selector("#import-result:has-text('skipped')")
    assert page.inner_text("#import-result") == (
        f"Imported 0 selection(s) and 0 human description(s); skipped {len(lines)} "
        "selection(s) and 0 description(s) already present."
    )


@pytest.fixture
def own_server(tmp_path: Path) -> Iterator[Any]:
    """A server of its own (adding tasks must not change the shared one's): the fixture store
    plus four stacked environments without tasks, serving a relational model fitted on it."""
    from backend.services.bootstrap import start_services
    from backend.settings import Settings
    from tests.browser.conftest import ADMIN_TOKEN, serve_in_thread
    from tests.browser.served_models import fit_model, serve
    from tests.services.test_generated_tasks import store_relational_environments

    data_dir = tmp_path / "data"
    seeding = Settings(data_dir=data_dir, seed_source="fixture", admin_token=ADMIN_TOKEN)
    services = start_services(seeding, say=lambda _m: None)
    store_relational_environments(services.factory)  # before the server reads its catalogue
    services.close()
    for server in serve_in_thread(data_dir, "admin-generated-tasks-backend"):
        running = server.app.state.services
        serve(running.factory, fit_model(running.factory, relational=True), "admin-test")
        running.registry.load_active(running.factory)
        yield server


def stored_tasks(server: Any) -> int:
    """Tasks in the server's store."""
    from sqlalchemy import func, select

    from annotation_db.models import Task

    with server.session() as session:
        return int(session.scalar(select(func.count()).select_from(Task)) or 0)


SUMMARY = re.compile(
    r"Model (\S+) described (\d+) object\(s\): (\d+) new task\(s\) added, "
    r"(\d+) description\(s\) were tasks already\."
)


def click_generated_tasks(page: Any) -> tuple[str, int, int, int]:
    """Click the button, wait for the answer and the result line; its figures:
    (version, generated, added, existing)."""
    with page.expect_response(lambda r: r.url.endswith("/api/admin/generated-tasks")) as answer:
        page.click("#generated-tasks")
    assert answer.value.status == 200
    page.wait_for_selector("#generated-tasks-result:has-text('tasks already')")
    page.wait_for_selector("#generated-tasks:not([disabled])")
    match = SUMMARY.fullmatch(page.inner_text("#generated-tasks-result"))
    assert match, page.inner_text("#generated-tasks-result")
    version, *counts = match.groups()
    generated, added, existing = map(int, counts)
    return version, generated, added, existing


def test_adding_generated_descriptions_as_tasks_says_what_it_added_then_adds_none(
    page: Any, own_server: Any
) -> None:
    """The button stores a task per new generated description and says so; again: 0 added."""
    catalog = own_server.app.state.services.catalog
    objects = sum(len(info.object_ids) for info in catalog.environments.values())
    version = own_server.get_json("/health")["model_version"]
    before = stored_tasks(own_server)
    sign_in(page, own_server, own_server.settings.admin_token)
    page.wait_for_selector("#dashboard:not([hidden])")

    first = click_generated_tasks(page)
    assert first[:2] == (version, objects)
    added, existing = first[2], first[3]
    assert added > 0
    assert stored_tasks(own_server) == before + added

    second = click_generated_tasks(page)
    assert second == (version, objects, 0, added + existing)
    assert stored_tasks(own_server) == before + added
