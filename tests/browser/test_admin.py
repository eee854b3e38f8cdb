"""The admin page in Chromium: token login, statistics, retraining with progress, export."""

from __future__ import annotations

import json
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
