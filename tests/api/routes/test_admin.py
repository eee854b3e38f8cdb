"""/api/admin/*: token check, stats, retrain, model versions, export and import."""

from __future__ import annotations

import csv
import io
import json
import time
import uuid
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from annotation_db.models import Selection
from backend.api import errors
from backend.services.bootstrap import Services

ADMIN_ROUTES = [
    ("get", "/api/admin/stats"),
    ("post", "/api/admin/retrain"),
    ("get", "/api/admin/retrain/1"),
    ("get", "/api/admin/models"),
    ("get", "/api/admin/export?format=jsonl"),
    ("post", "/api/admin/import"),
    ("get", "/api/admin/description-stats"),
    ("post", "/api/admin/generated-tasks"),
]


@pytest.mark.parametrize(("method", "path"), ADMIN_ROUTES)
def test_admin_routes_refuse_without_the_token(client: TestClient, method: str, path: str) -> None:
    missing = getattr(client, method)(path)
    assert missing.status_code == 401
    assert missing.json()["detail"] == errors.ADMIN_TOKEN_MISSING
    wrong = getattr(client, method)(path, headers={"Authorization": "Bearer not-the-token"})
    assert wrong.status_code == 403
    assert wrong.json()["detail"] == errors.ADMIN_TOKEN_INVALID


def wait_for_job(client: TestClient, admin: dict[str, str], job_id: int) -> dict[str, Any]:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        job = client.get(f"/api/admin/retrain/{job_id}", headers=admin).json()
        assert 0.0 <= job["progress"] <= 1.0
        if job["state"] in ("done", "failed"):
            return job
        time.sleep(0.05)
    raise AssertionError(f"retrain job {job_id} did not finish")


def answer_tasks(client: TestClient, n: int) -> dict[str, str]:
    player = {"X-Player-Token": client.post("/api/players").json()["token"]}
    for _ in range(n):
        task = client.get("/api/tasks/next", headers=player).json()
        body = {
            "task_id": task["task_id"],
            "outcome": "selected",
            "selected": [task["objects"][0]["id"]],
            "client_id": str(uuid.uuid4()),
        }
        assert client.post("/api/selections", headers=player, json=body).status_code == 201
    return player


def test_retrain_changes_the_active_model_and_identify_names_it(
    client: TestClient, admin: dict[str, str]
) -> None:
    before = client.get("/health").json()["model_version"]
    answer_tasks(client, 3)
    response = client.post("/api/admin/retrain", headers=admin, json={"include_synthetic": True})
    assert response.status_code == 202
    job = wait_for_job(client, admin, response.json()["job_id"])
    assert job["state"] == "done", job
    assert job["model_version"] not in (None, before)
    assert client.get("/health").json()["model_version"] == job["model_version"]
    identified = client.post("/identify", json={"description": "left", "environment_id": "fx1"})
    assert identified.json()["model_version"] == job["model_version"]
    models = client.get("/api/admin/models", headers=admin).json()
    assert [m["active"] for m in models].count(True) == 1
    assert models[0]["version"] == job["model_version"] and models[0]["active"]
    assert models[0]["n_identifications"] == models[1]["n_identifications"] + 3


def test_failed_retrain_keeps_the_previous_model(client: TestClient, admin: dict[str, str]) -> None:
    before = client.get("/health").json()["model_version"]
    # no human selections and no synthetic seed: nothing to train on
    job_id = client.post(
        "/api/admin/retrain", headers=admin, json={"include_synthetic": False}
    ).json()["job_id"]
    job = wait_for_job(client, admin, job_id)
    assert job["state"] == "failed"
    assert "no identifications to train on" in job["message"]
    assert client.get("/health").json()["model_version"] == before


def test_unknown_job_is_404(client: TestClient, admin: dict[str, str]) -> None:
    response = client.get("/api/admin/retrain/4242", headers=admin)
    assert response.status_code == 404
    assert response.json()["detail"] == errors.JOB_NOT_FOUND.format(id=4242)


def test_stats_have_counts_gold_agreement_and_table_one(
    client: TestClient, admin: dict[str, str], services: Services
) -> None:
    answer_tasks(client, 2)
    stats = client.get("/api/admin/stats", headers=admin).json()
    assert stats["totals"]["selections"] == 2
    assert stats["totals"]["tasks"] == len(services.catalog.tasks)
    assert sum(e["human"] for e in stats["environments"]) == 2
    assert len(stats["descriptions"]) == len(services.catalog.tasks)
    assert -1.0 <= stats["synthetic_agreement"]["alpha"] <= 1.0
    assert 0.0 <= stats["synthetic_agreement"]["jaccard"] <= 1.0
    assert any(p["synthetic"] and 0 <= p["gold_accuracy"] <= 1 for p in stats["players"])
    table = stats["cross_validation"]
    assert {r["name"] for r in table["environments"]} == set(services.catalog.environments)
    assert 0.0 < table["average"]["t_lklh"] <= 1.0
    assert stats["model_version"] == services.registry.version


def _export(client: TestClient, admin: dict[str, str], fmt: str) -> str:
    response = client.get(f"/api/admin/export?format={fmt}", headers=admin)
    assert response.status_code == 200
    assert f"deixis-selections.{fmt}" in response.headers["content-disposition"]
    return response.text


def test_export_has_every_selection_with_annotator_ids(
    client: TestClient, admin: dict[str, str], services: Services
) -> None:
    answer_tasks(client, 2)
    with services.factory() as session:
        total = session.scalar(select(func.count()).select_from(Selection))
    lines = [json.loads(line) for line in _export(client, admin, "jsonl").splitlines()]
    assert len(lines) == total
    assert all(line["player_id"] and line["environment_id"] for line in lines)
    assert sum(not line["synthetic"] for line in lines) == 2
    rows = list(csv.DictReader(io.StringIO(_export(client, admin, "csv"))))
    assert len(rows) == total
    assert rows[0]["client_id"] == lines[0]["client_id"]
    assert client.get("/api/admin/export?format=xml", headers=admin).status_code == 422


def test_import_round_trip_skips_duplicates(
    client: TestClient, admin: dict[str, str], services: Services
) -> None:
    answer_tasks(client, 2)
    exported = _export(client, admin, "jsonl")
    response = client.post(
        "/api/admin/import",
        headers=admin,
        files={"file": ("x.jsonl", exported, "application/x-ndjson")},
    )
    assert response.status_code == 200
    assert response.json() == {"imported": 0, "skipped_duplicates": len(exported.splitlines()),
                               "human_descriptions_imported": 0, "human_descriptions_skipped": 0}
    fresh = json.loads(exported.splitlines()[-1]) | {"client_id": str(uuid.uuid4())}
    raw = client.post("/api/admin/import", headers=admin, content=json.dumps(fresh) + "\n")
    assert raw.json() == {"imported": 1, "skipped_duplicates": 0,
                          "human_descriptions_imported": 0, "human_descriptions_skipped": 0}


def test_bad_import_line_stores_nothing(
    client: TestClient, admin: dict[str, str], services: Services
) -> None:
    task = next(t for t in services.catalog.tasks.values() if t.environment_id == "fx1")
    good = {
        "client_id": str(uuid.uuid4()),
        "player_id": "p1",
        "environment_id": "fx1",
        "description": task.description,
        "outcome": "selected",
        "selected": ["a"],
    }
    bad = good | {"client_id": str(uuid.uuid4()), "selected": ["nope"]}
    with services.factory() as session:
        before = session.scalar(select(func.count()).select_from(Selection))
    body = json.dumps(good) + "\n" + json.dumps(bad) + "\n"
    response = client.post("/api/admin/import", headers=admin, content=body)
    assert response.status_code == 422
    assert response.json()["detail"].startswith("line 2:")
    with services.factory() as session:
        assert session.scalar(select(func.count()).select_from(Selection)) == before


def test_import_refuses_client_ids_the_api_refuses(
    client: TestClient, admin: dict[str, str], services: Services
) -> None:
    line = json.loads(_export(client, admin, "jsonl").splitlines()[0])
    with services.factory() as session:
        before = session.scalar(select(func.count()).select_from(Selection))
    for client_id in ("x'; DROP TABLE selections; --", "short", "a" * 65):
        body = json.dumps(line | {"client_id": client_id})
        response = client.post("/api/admin/import", headers=admin, content=body)
        assert response.status_code == 422
        assert "client_id must be" in response.json()["detail"]
    with services.factory() as session:
        assert session.scalar(select(func.count()).select_from(Selection)) == before


def test_export_and_import_carry_human_descriptions(
    client: TestClient, admin: dict[str, str], player: dict[str, str], services: Services
) -> None:
    from annotation_db.models import HumanDescription

    task = client.get("/api/describe-tasks/next", headers=player).json()
    words = [task["lexicon"][10], task["lexicon"][0]]
    made = client.post("/api/descriptions", headers=player, json={
        "environment_id": task["environment_id"], "target": task["target"]["id"],
        "symbols": words, "client_id": str(uuid.uuid4())}).json()
    exported = _export(client, admin, "jsonl")
    described = [json.loads(x) for x in exported.splitlines() if '"human_description"' in x]
    assert [(d["description_id"], d["symbols"], d["task_id"]) for d in described] == [
        (made["description_id"], words, made["task_id"])
    ]
    again = client.post("/api/admin/import", headers=admin, content=exported).json()
    assert again["imported"] == 0
    assert (again["human_descriptions_imported"], again["human_descriptions_skipped"]) == (0, 1)
    # Another player's copy of it (new client id, a relation word the plain model lacks: the
    # import takes the bundled lexicon's words) is stored with its task, served at once.
    copy = described[0] | {"client_id": str(uuid.uuid4()), "player_id": "imported-1",
                           "symbols": [words[0], "next_to", words[1]], "description": None}
    copy = {k: v for k, v in copy.items() if v is not None}
    response = client.post("/api/admin/import", headers=admin, content=json.dumps(copy))
    assert response.status_code == 200
    assert response.json()["human_descriptions_imported"] == 1
    text = f"{words[0]} next_to {words[1]}"
    assert any(t.description == text for t in services.catalog.tasks.values())
    with services.factory() as session:
        rows = session.scalars(select(HumanDescription.symbols).order_by(HumanDescription.id))
        assert list(rows) == [words, [words[0], "next_to", words[1]]]
