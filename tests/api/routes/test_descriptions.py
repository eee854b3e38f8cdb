"""The describe round: GET /api/describe-tasks/next, POST /api/descriptions, the task it makes."""

from __future__ import annotations

import uuid
from typing import Any

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from annotation_db.models import HumanDescription, Task
from annotation_db.training import selection_target, training_snapshot
from backend.api import errors
from backend.api.schemas import DescribeTaskOut, HumanDescriptionOut
from backend.identification.dataset import TARGET_FLOOR
from backend.services.bootstrap import Services


def new_player(client: TestClient, name: str) -> dict[str, str]:
    response = client.post("/api/players", json={"display_name": name})
    assert response.status_code == 201
    return {"X-Player-Token": response.json()["token"]}


def describe_task(client: TestClient, player: dict[str, str]) -> dict[str, Any]:
    response = client.get("/api/describe-tasks/next", headers=player)
    assert response.status_code == 200
    return response.json()


def post(client: TestClient, player: dict[str, str], **body: Any) -> Any:
    body.setdefault("client_id", str(uuid.uuid4()))
    return client.post("/api/descriptions", headers=player, json=body)


def served_model(services: Services) -> Any:
    served = services.registry.current
    assert served is not None
    return served.model


def stored(services: Services) -> int:
    with services.factory() as session:
        return session.scalar(select(func.count()).select_from(HumanDescription)) or 0


def test_next_describe_task_names_a_target_of_the_environment_and_the_lexicon(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    task = describe_task(client, player)
    DescribeTaskOut.model_validate(task)
    info = services.catalog.environments[task["environment_id"]]
    assert [o["id"] for o in task["objects"]] == list(info.object_ids)
    assert task["target"] in task["objects"]
    assert task["lexicon"] == list(served_model(services).lexicon_.symbols)
    assert client.get(task["image_url"]).headers["content-type"] == "image/png"
    assert client.get("/api/describe-tasks/next").status_code == 401


def test_describe_targets_spread_over_the_least_described_objects(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    first = describe_task(client, player)
    symbols = first["lexicon"][:2]
    target = first["target"]["id"]
    response = post(client, player, environment_id=first["environment_id"], target=target,
                    symbols=symbols)
    assert response.status_code == 201
    # The described object now has one description; every other object has none.
    for name in ("second", "third"):
        again = describe_task(client, new_player(client, name))
        assert (again["environment_id"], again["target"]["id"]) != (
            first["environment_id"], target
        )


def test_submit_stores_the_description_its_task_and_the_models_reading(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    task = describe_task(client, player)
    symbols = [task["lexicon"][3], task["lexicon"][0]]
    response = post(client, player, environment_id=task["environment_id"],
                    target=task["target"]["id"], symbols=symbols)
    assert response.status_code == 201
    body = response.json()
    HumanDescriptionOut.model_validate(body)
    assert body["duplicate"] is False
    info = services.catalog.environments[task["environment_id"]]
    p = served_model(services).predict_proba(info.environment, tuple(symbols))
    assert body["model_says"]["object_id"] == info.object_ids[int(np.argmax(p))]
    assert abs(body["model_says"]["probability"] - float(p.max())) < 1e-9
    with services.factory() as session:
        row = session.get(HumanDescription, body["description_id"])
        assert row is not None and row.symbols == symbols and row.target == task["target"]["id"]
        made = session.get(Task, body["task_id"])
        assert made is not None and made.environment_id == task["environment_id"]
        assert made.description.text == f"{task['lexicon'][0]} {task['lexicon'][3]}"
        assert not made.is_gold
    assert services.catalog.tasks[body["task_id"]].description == made.description.text


def test_repeated_client_id_is_stored_once(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    task = describe_task(client, player)
    body = {"environment_id": task["environment_id"], "target": task["target"]["id"],
            "symbols": task["lexicon"][:1], "client_id": str(uuid.uuid4())}
    first = post(client, player, **body)
    before = stored(services)
    again = post(client, player, **body)
    assert first.status_code == 201 and again.status_code == 200
    assert again.json()["duplicate"] is True
    assert again.json()["description_id"] == first.json()["description_id"]
    assert stored(services) == before
    other = post(client, new_player(client, "thief"), **body)
    assert other.status_code == 409
    assert other.json()["detail"] == errors.DESCRIPTION_CLIENT_ID_CONFLICT
    assert stored(services) == before


def test_unknown_symbol_is_422_with_the_lexicon_and_nothing_is_stored(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    task = describe_task(client, player)
    response = post(client, player, environment_id=task["environment_id"],
                    target=task["target"]["id"], symbols=[task["lexicon"][0], "purple"])
    assert response.status_code == 422
    assert response.json()["lexicon"] == task["lexicon"]
    assert "purple" in response.json()["detail"]
    assert stored(services) == 0


def test_too_many_or_no_symbols_are_422(client: TestClient, player: dict[str, str]) -> None:
    task = describe_task(client, player)
    where = {"environment_id": task["environment_id"], "target": task["target"]["id"]}
    assert post(client, player, **where, symbols=task["lexicon"][:5]).status_code == 422
    assert post(client, player, **where, symbols=[]).status_code == 422


def test_unknown_target_or_environment_is_422(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    task = describe_task(client, player)
    info = services.catalog.environments[task["environment_id"]]
    response = post(client, player, environment_id=info.id, target="no-such-object",
                    symbols=task["lexicon"][:1])
    assert response.status_code == 422
    assert response.json()["detail"] == errors.UNKNOWN_TARGET.format(
        target="no-such-object", environment=info.id, objects=", ".join(info.object_ids)
    )
    response = post(client, player, environment_id="nowhere", target=task["target"]["id"],
                    symbols=task["lexicon"][:1])
    assert response.status_code == 422
    assert stored(services) == 0


def test_describe_submits_are_rate_limited(settings_for: Any) -> None:
    from backend.api.main import create_app

    with TestClient(create_app(settings_for(describe_rate_per_minute=2))) as client:
        player = new_player(client, "fast")
        task = describe_task(client, player)
        where = {"environment_id": task["environment_id"], "target": task["target"]["id"]}
        codes = [post(client, player, **where, symbols=task["lexicon"][:1]).status_code
                 for _ in range(3)]
        assert codes == [201, 201, 429]


def _tasks_until(client: TestClient, player: dict[str, str], task_id: int) -> bool:
    """Skip tasks until ``task_id`` is served (True) or every task was seen (False)."""
    while True:
        response = client.get("/api/tasks/next", headers=player)
        if response.status_code == 404:
            return False
        task = response.json()
        if task["task_id"] == task_id:
            return True
        skip = {"task_id": task["task_id"], "outcome": "skip", "client_id": str(uuid.uuid4())}
        assert client.post("/api/selections", headers=player, json=skip).status_code == 201


def test_the_description_becomes_a_task_for_others_never_its_author(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    task = describe_task(client, player)
    # Three symbols: a description the seed has no task for, so the task is new.
    symbols = task["lexicon"][:3]
    response = post(client, player, environment_id=task["environment_id"],
                    target=task["target"]["id"], symbols=symbols)
    task_id = response.json()["task_id"]
    assert not _tasks_until(client, player, task_id)  # the author never gets it

    other = new_player(client, "reader")
    assert _tasks_until(client, other, task_id)
    target = task["target"]["id"]
    answer = {"task_id": task_id, "outcome": "selected", "selected": [target],
              "client_id": str(uuid.uuid4())}
    selection = client.post("/api/selections", headers=other, json=answer)
    assert selection.status_code == 201
    ids = [o["id"] for o in task["objects"]]
    expected = np.full(len(ids), TARGET_FLOOR)
    expected[ids.index(target)] = 1 - TARGET_FLOOR * (len(ids) - 1)
    with services.factory() as session:
        np.testing.assert_allclose(
            selection_target(session, selection.json()["selection_id"]), expected
        )
        snapshot = training_snapshot(session, include_synthetic=False)
    assert selection.json()["selection_id"] in snapshot.selection_ids


def test_admin_description_stats_count_others_selections_of_the_target(
    client: TestClient, player: dict[str, str], services: Services, admin: dict[str, str]
) -> None:
    from backend.identification.describe import describe

    assert client.get("/api/admin/description-stats").status_code == 401
    task = describe_task(client, player)
    target = task["target"]["id"]
    symbols = task["lexicon"][:3]
    made = post(client, player, environment_id=task["environment_id"], target=target,
                symbols=symbols).json()
    others = [o["id"] for o in task["objects"] if o["id"] != target]
    answers = [(new_player(client, "hit"), [target, others[0]]), (new_player(client, "miss"),
               [others[0]]), (player, [target])]  # the author's own answer is not counted
    for who, selected in answers:
        body = {"task_id": made["task_id"], "outcome": "selected", "selected": selected,
                "client_id": str(uuid.uuid4())}
        assert client.post("/api/selections", headers=who, json=body).status_code == 201

    stats = client.get("/api/admin/description-stats", headers=admin).json()
    rows = stats["rows"]
    human = [r for r in rows if r["source"] == "human"]
    assert human == [{
        "environment_id": task["environment_id"], "source": "human", "target": target,
        "description": services.catalog.tasks[made["task_id"]].description,
        "task_id": made["task_id"], "selections": 2, "correct": 1, "share": 0.5,
    }]
    model = served_model(services)
    generated = {(r["environment_id"], r["target"]): r for r in rows if r["source"] == "generated"}
    for info in services.catalog.environments.values():
        for oid in info.object_ids:
            best = describe(model, info.environment, oid, top_k=1)[0]
            assert generated[(info.id, oid)]["description"] == best.text
    envs = [r["environment_id"] for r in rows]
    assert envs == sorted(envs)
    for env in set(envs):
        shares = [r["share"] for r in rows if r["environment_id"] == env and r["share"] is not None]
        assert shares == sorted(shares, reverse=True)


def test_a_second_server_on_the_same_store_serves_the_new_task(
    client: TestClient, player: dict[str, str], settings: Any
) -> None:
    from backend.api.main import create_app

    with TestClient(create_app(settings)) as replica:  # started before the description exists
        task = describe_task(client, player)
        made = post(client, player, environment_id=task["environment_id"],
                    target=task["target"]["id"], symbols=task["lexicon"][:3]).json()
        reader = new_player(replica, "elsewhere")
        assert _tasks_until(replica, reader, made["task_id"])
        answer = {"task_id": made["task_id"], "outcome": "selected",
                  "selected": [task["target"]["id"]], "client_id": str(uuid.uuid4())}
        assert replica.post("/api/selections", headers=reader, json=answer).status_code == 201


def test_a_replica_accepts_answers_to_a_task_it_has_not_served_yet(
    client: TestClient, player: dict[str, str], settings: Any
) -> None:
    """Behind a load balancer the submit may reach a replica that never listed the task."""
    from backend.api.main import create_app

    with TestClient(create_app(settings)) as replica:  # its catalogue predates the task
        task = describe_task(client, player)
        made = post(client, player, environment_id=task["environment_id"],
                    target=task["target"]["id"], symbols=task["lexicon"][:2]).json()
        reader = new_player(replica, "balanced")
        answer = {"task_id": made["task_id"], "outcome": "selected",
                  "selected": [task["target"]["id"]], "client_id": str(uuid.uuid4())}
        assert replica.post("/api/selections", headers=reader, json=answer).status_code == 201
        unknown = {**answer, "task_id": 10**6, "client_id": str(uuid.uuid4())}
        assert replica.post("/api/selections", headers=reader, json=unknown).status_code == 404


def test_the_game_alternates_describe_rounds_by_default(client: TestClient) -> None:
    from backend.settings import Settings

    assert Settings().describe_every == 4
    body = client.get("/api/describe-tasks/config").json()
    assert set(body) == {"describe_every"} and body["describe_every"] >= 0
