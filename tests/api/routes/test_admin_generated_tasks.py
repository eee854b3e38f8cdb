"""POST /api/admin/generated-tasks: the serving model's descriptions become tasks that players
are served, and their answers show in the describe-round table."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from backend.api import errors
from backend.api.main import create_app
from backend.identification.lexicon import load_lexicon
from backend.services.bootstrap import Services
from backend.settings import Settings
from tests.browser.served_models import fit_model, serve
from tests.services.test_generated_tasks import store_relational_environments, task_count

ROUTE = "/api/admin/generated-tasks"


@pytest.fixture
def stacked(client: TestClient, services: Services, settings: Settings) -> Iterator[TestClient]:
    """A server restarted on the store with four stacked environments (no tasks) added,
    serving a relational model fitted on it, as after a retrain."""
    store_relational_environments(services.factory)
    with TestClient(create_app(settings)) as restarted:
        running: Services = restarted.app.state.services  # type: ignore[attr-defined]
        serve(running.factory, fit_model(running.factory, relational=True), "relational")
        assert running.registry.load_active(running.factory)
        yield restarted


def generated_rows(client: TestClient, admin: dict[str, str]) -> list[dict[str, Any]]:
    response = client.get("/api/admin/description-stats", headers=admin)
    assert response.status_code == 200
    return [r for r in response.json()["rows"] if r["source"] == "generated"]


def test_it_refuses_without_the_admin_token(client: TestClient, services: Services) -> None:
    before = task_count(services.factory)
    missing = client.post(ROUTE)
    assert missing.status_code == 401 and missing.json()["detail"] == errors.ADMIN_TOKEN_MISSING
    wrong = client.post(ROUTE, headers={"Authorization": "Bearer not-the-token"})
    assert wrong.status_code == 403 and wrong.json()["detail"] == errors.ADMIN_TOKEN_INVALID
    assert task_count(services.factory) == before


def test_without_a_model_it_is_409(tmp_path: Path) -> None:
    token = "t" * 24
    settings = Settings(data_dir=tmp_path / "empty", seed_source="none", admin_token=token)
    with TestClient(create_app(settings)) as empty:
        response = empty.post(ROUTE, headers={"Authorization": f"Bearer {token}"})
    assert response.status_code == 409
    assert response.json()["detail"] == errors.NO_MODEL


def test_generated_descriptions_without_a_task_become_tasks_once(
    stacked: TestClient, admin: dict[str, str]
) -> None:
    running: Services = stacked.app.state.services  # type: ignore[attr-defined]
    before = task_count(running.factory)
    untasked = [r for r in generated_rows(stacked, admin) if r["task_id"] is None]
    assert untasked  # the stacked environments have no tasks
    first = stacked.post(ROUTE, headers=admin)
    assert first.status_code == 200, first.text
    body = first.json()
    objects = sum(len(i.object_ids) for i in running.catalog.environments.values())
    assert body["generated"] == objects
    assert body["model_version"] == running.registry.version
    assert body["added"] == len({(r["environment_id"], r["description"]) for r in untasked})
    assert task_count(running.factory) == before + body["added"]
    assert all(r["task_id"] is not None for r in generated_rows(stacked, admin))
    second = stacked.post(ROUTE, headers=admin).json()
    assert second["added"] == 0
    assert second["existing"] == body["added"] + body["existing"]
    assert task_count(running.factory) == before + body["added"]


def test_a_generated_task_is_served_and_its_answer_is_counted(
    stacked: TestClient, admin: dict[str, str]
) -> None:
    untasked = {
        (r["environment_id"], r["description"]): r
        for r in generated_rows(stacked, admin)
        if r["task_id"] is None
    }
    assert stacked.post(ROUTE, headers=admin).json()["added"] == len(untasked)
    reader = {"X-Player-Token": stacked.post("/api/players", json={}).json()["token"]}
    for _ in range(200):
        task = stacked.get("/api/tasks/next", headers=reader).json()
        row = untasked.get((task["environment_id"], task["description"]))
        if row is not None:
            break
        skip = {"task_id": task["task_id"], "outcome": "skip", "client_id": str(uuid.uuid4())}
        assert stacked.post("/api/selections", headers=reader, json=skip).status_code == 201
    else:
        raise AssertionError("no generated task was served in 200 tasks")
    answer = {"task_id": task["task_id"], "outcome": "selected", "selected": [row["target"]],
              "client_id": str(uuid.uuid4())}
    assert stacked.post("/api/selections", headers=reader, json=answer).status_code == 201
    counted = [r for r in generated_rows(stacked, admin) if r["task_id"] == task["task_id"]]
    assert [(r["target"], r["selections"], r["correct"], r["share"]) for r in counted] == [
        (row["target"], 1, 1, 1.0)
    ]


def test_a_relational_description_is_stored_with_its_landmark_after_the_relation(
    stacked: TestClient, admin: dict[str, str]
) -> None:
    lexicon = load_lexicon()
    assert stacked.post(ROUTE, headers=admin).status_code == 200
    relational = [
        r for r in generated_rows(stacked, admin)
        if lexicon.parse_description(r["description"]).is_relational
    ]
    assert relational, "the stacked environments should have a relational description"
    running: Services = stacked.app.state.services  # type: ignore[attr-defined]
    for row in relational:
        stored = running.catalog.tasks[row["task_id"]].description.split()
        parsed = lexicon.parse_description(stored)
        assert parsed.relation is not None
        at = stored.index(parsed.relation)
        assert stored[:at] == sorted(parsed.referent, key=lexicon.index)
        assert stored[at + 1 :] == sorted(parsed.landmark, key=lexicon.index) != []
        assert parsed.words == tuple(lexicon.parse_description(row["description"]).words)
