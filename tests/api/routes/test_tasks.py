"""GET /api/tasks/next."""

from __future__ import annotations

import uuid

from fastapi.testclient import TestClient

from backend.api import errors
from backend.services.bootstrap import Services


def submit_skip(client: TestClient, player: dict[str, str], task_id: int) -> None:
    """Skip a task (a stored answer that removes it from the player's queue)."""
    response = client.post(
        "/api/selections",
        headers=player,
        json={"task_id": task_id, "outcome": "skip", "client_id": str(uuid.uuid4())},
    )
    assert response.status_code == 201, response.text


def test_next_task_has_the_contract_fields_and_no_gold_or_answers(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    response = client.get("/api/tasks/next", headers=player)
    assert response.status_code == 200
    task = response.json()
    assert set(task) == {
        "task_id",
        "environment_id",
        "description",
        "image_url",
        "image_width",
        "image_height",
        "objects",
        "progress",
    }
    info = services.catalog.environments[task["environment_id"]]
    assert task["image_url"] == f"/api/environments/{info.id}/image.png"
    assert [o["id"] for o in task["objects"]] == list(info.object_ids)
    assert all(len(o["outline"]) >= 3 for o in task["objects"])
    assert task["progress"] == {"done": 0, "goal": 30}
    assert task["description"] == services.catalog.tasks[task["task_id"]].description


def test_needs_a_valid_player_token(client: TestClient) -> None:
    assert client.get("/api/tasks/next").json()["detail"] == errors.PLAYER_TOKEN_MISSING
    response = client.get("/api/tasks/next", headers={"X-Player-Token": "forged"})
    assert response.status_code == 401
    assert response.json()["detail"] == errors.PLAYER_TOKEN_INVALID


def test_each_task_once_per_player_then_no_tasks_left(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    seen = []
    for _ in range(len(services.catalog.tasks)):
        task = client.get("/api/tasks/next", headers=player).json()
        seen.append(task["task_id"])
        submit_skip(client, player, task["task_id"])
    assert sorted(seen) == sorted(services.catalog.tasks)
    response = client.get("/api/tasks/next", headers=player)
    assert response.status_code == 404
    assert response.json()["detail"] == errors.NO_TASKS_LEFT


def test_players_get_their_own_order(client: TestClient) -> None:
    firsts = set()
    for index in range(6):
        token = client.post("/api/players", json={"display_name": f"p{index}"}).json()["token"]
        firsts.add(
            client.get("/api/tasks/next", headers={"X-Player-Token": token}).json()["task_id"]
        )
    assert len(firsts) > 1
