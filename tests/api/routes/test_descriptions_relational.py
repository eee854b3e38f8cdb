"""Relation words in the describe round: offered only when the serving model has them, validated
on the server (one relation, landmark words after it), stored with their structure."""

from __future__ import annotations

import uuid
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from annotation_db.models import HumanDescription, Task
from annotation_db.training import training_snapshot
from backend.identification.lexicon import load_lexicon
from backend.identification.model import IdentificationModel
from backend.services.bootstrap import Services
from backend.services.descriptions import (
    DescriptionRejected,
    check_description,
    listing,
    task_text,
)
from tests.browser.served_models import fit_model, serve


def stored(services: Services) -> int:
    with services.factory() as session:
        return session.scalar(select(func.count()).select_from(HumanDescription)) or 0


def serve_fitted(services: Services, relational: bool) -> IdentificationModel:
    model = fit_model(services.factory, relational=relational)
    version = serve(services.factory, model, "relational" if relational else "plain")
    assert services.registry.load_active(services.factory)
    assert services.registry.version == version
    return model


@pytest.fixture
def relational_model(client: TestClient, services: Services) -> IdentificationModel:
    """A model with parameters for every relation, serving."""
    return serve_fitted(services, relational=True)


def describe_task(client: TestClient, player: dict[str, str]) -> dict[str, Any]:
    response = client.get("/api/describe-tasks/next", headers=player)
    assert response.status_code == 200
    return response.json()


def post(
    client: TestClient, player: dict[str, str], task: dict[str, Any], symbols: list[str]
) -> Any:
    body = {"environment_id": task["environment_id"], "target": task["target"]["id"],
            "symbols": symbols, "client_id": str(uuid.uuid4())}
    return client.post("/api/descriptions", headers=player, json=body)


# ----------------------------------------------------------------------------- the rules


def test_check_description_splits_referent_relation_and_landmark() -> None:
    lexicon = load_lexicon()
    parsed = check_description(["red", "big", "next_to", "blue"], lexicon)
    parts = (parsed.referent, parsed.relation, parsed.landmark)
    assert parts == (("red", "big"), "next_to", ("blue",))
    assert check_description(["on", "green"], lexicon).referent == ()
    same = check_description(["red", "next_to", "red"], lexicon)  # a red block next to a red one
    assert same.words == ("red", "next_to", "red")
    assert check_description(["left", "green", "left"], lexicon).words == ("left", "green")


@pytest.mark.parametrize(
    ("words", "message"),
    [
        (["red", "next_to"], "the relation 'next_to' needs landmark words after it"),
        (["red", "on", "blue", "left_of", "green"], "has 2 relations (on, left_of)"),
        (["red", "nextto", "blue"], "word(s) 'nextto' are not in the lexicon"),
        (["Red"], "word(s) 'Red' are not in the lexicon"),
        (["red blue"], "word(s) 'red blue' are not in the lexicon"),
        ([], "a description has 1-4 lexicon words and at most one relation word"),
        (["red", "big", "tall", "left", "next_to", "blue"], "a description has 1-4 lexicon words"),
    ],
)
def test_check_description_refuses_with_a_reason(words: list[str], message: str) -> None:
    with pytest.raises(DescriptionRejected) as refused:
        check_description(words, load_lexicon())
    assert message in str(refused.value)
    if "lexicon" in message:  # the words the player may use are listed, relations included
        assert str(refused.value).endswith(listing(load_lexicon()))


def test_task_text_orders_each_part_and_keeps_the_landmark_after_the_relation() -> None:
    lexicon = load_lexicon()
    text = task_text(check_description(["big", "red", "left_of", "blue", "tall"], lexicon), lexicon)
    assert text == "big red left_of tall blue"
    flipped = task_text(check_description(["blue", "left_of", "red"], lexicon), lexicon)
    assert flipped == "blue left_of red"
    assert task_text(check_description(["green", "left"], lexicon), lexicon) == "left green"


# ----------------------------------------------------------------------------- the routes


def test_a_plain_model_offers_no_relation_words_and_refuses_them(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    serve_fitted(services, relational=False)
    assert client.get("/api/lexicon").json()["relations"] == []
    task = describe_task(client, player)
    assert task["relations"] == []
    response = post(client, player, task, ["red", "next_to", "blue"])
    assert response.status_code == 422
    assert "'next_to'" in response.json()["detail"]
    assert response.json()["relations"] == []
    assert stored(services) == 0


def test_a_relational_model_offers_its_relations(
    client: TestClient, player: dict[str, str], relational_model: IdentificationModel
) -> None:
    relations = list(relational_model.lexicon_.relations)
    assert set(relations) == {"next_to", "left_of", "right_of", "behind", "in_front_of", "on"}
    lexicon = client.get("/api/lexicon").json()
    assert lexicon["relations"] == relations
    assert lexicon["symbols"] == list(relational_model.lexicon_.symbols)
    assert describe_task(client, player)["relations"] == relations


def test_a_relational_description_is_stored_with_its_structure_and_read_by_the_model(
    client: TestClient,
    player: dict[str, str],
    services: Services,
    relational_model: IdentificationModel,
) -> None:
    task = describe_task(client, player)
    clicked = ["red", "big", "next_to", "blue"]
    response = post(client, player, task, clicked)
    assert response.status_code == 201
    body = response.json()
    info = services.catalog.environments[task["environment_id"]]
    p = relational_model.predict_proba(info.environment, tuple(clicked))
    assert body["model_says"]["object_id"] == info.object_ids[int(np.argmax(p))]
    assert abs(body["model_says"]["probability"] - float(p.max())) < 1e-9
    # The relation must matter: the referent words alone give another reading.
    assert not np.allclose(p, relational_model.predict_proba(info.environment, ("red", "big")))
    with services.factory() as session:
        row = session.get(HumanDescription, body["description_id"])
        assert row is not None and row.symbols == clicked
        made = session.get(Task, body["task_id"])
        assert made is not None and made.description.text == "big red next_to blue"
    assert services.catalog.tasks[body["task_id"]].description == "big red next_to blue"


@pytest.mark.parametrize(
    ("symbols", "message"),
    [
        (["red", "next_to"], "the relation 'next_to' needs landmark words after it"),
        (["on", "red", "left_of", "blue"], "the description has 2 relations (on, left_of)"),
        (["red", "big", "tall", "left", "next_to", "blue"], None),  # 6 words: the schema refuses
        (["red", "big", "tall", "left", "next_to"], "needs landmark words"),
        (["red", "big", "tall", "left", "white"], "a description has 1-4 lexicon words"),
    ],
)
def test_an_invalid_relational_description_is_422_and_nothing_is_stored(
    client: TestClient,
    player: dict[str, str],
    services: Services,
    relational_model: IdentificationModel,
    symbols: list[str],
    message: str | None,
) -> None:
    task = describe_task(client, player)
    tasks_before = len(services.catalog.tasks)
    with services.factory() as session:
        db_tasks = session.scalar(select(func.count()).select_from(Task))
    response = post(client, player, task, symbols)
    assert response.status_code == 422
    if message is not None:
        assert message in response.json()["detail"]
        assert response.json()["lexicon"] == list(relational_model.lexicon_.symbols)
        assert response.json()["relations"] == list(relational_model.lexicon_.relations)
    assert stored(services) == 0
    assert len(services.catalog.tasks) == tasks_before
    with services.factory() as session:
        assert session.scalar(select(func.count()).select_from(Task)) == db_tasks


def test_the_relational_task_goes_to_another_player_and_trains_with_its_structure(
    client: TestClient,
    player: dict[str, str],
    services: Services,
    relational_model: IdentificationModel,
) -> None:
    task = describe_task(client, player)
    made = post(client, player, task, ["on", "green"]).json()
    reader = {"X-Player-Token": client.post("/api/players", json={}).json()["token"]}
    while True:
        next_task = client.get("/api/tasks/next", headers=reader).json()
        if next_task["task_id"] == made["task_id"]:
            break
        skip = {"task_id": next_task["task_id"], "outcome": "skip", "client_id": str(uuid.uuid4())}
        assert client.post("/api/selections", headers=reader, json=skip).status_code == 201
    assert next_task["description"] == "on green"
    answer = {"task_id": made["task_id"], "outcome": "selected",
              "selected": [task["target"]["id"]], "client_id": str(uuid.uuid4())}
    assert client.post("/api/selections", headers=reader, json=answer).status_code == 201
    with services.factory() as session:
        dataset = training_snapshot(session, include_synthetic=False).dataset
    assert [i.description for i in dataset.identifications] == [("on", "green")]


def test_the_admin_table_matches_descriptions_by_referent_and_landmark_apart() -> None:
    from backend.services.stats import words_key

    relations = set(load_lexicon().relations)
    assert words_key(("red", "big", "next_to", "blue"), relations) == words_key(
        ("big", "red", "next_to", "blue"), relations
    )
    assert words_key(("red", "next_to", "blue"), relations) != words_key(
        ("blue", "next_to", "red"), relations
    )
    assert words_key(("green", "left"), relations) == words_key(("left", "green"), relations)


def test_the_admin_table_lists_a_relational_human_description(
    client: TestClient,
    player: dict[str, str],
    admin: dict[str, str],
    relational_model: IdentificationModel,
) -> None:
    task = describe_task(client, player)
    made = post(client, player, task, ["yellow", "left_of", "green"]).json()
    reader = {"X-Player-Token": client.post("/api/players", json={}).json()["token"]}
    answer = {"task_id": made["task_id"], "outcome": "selected",
              "selected": [task["target"]["id"]], "client_id": str(uuid.uuid4())}
    assert client.post("/api/selections", headers=reader, json=answer).status_code == 201
    rows = client.get("/api/admin/description-stats", headers=admin).json()["rows"]
    human = [r for r in rows if r["source"] == "human"]
    assert [(r["description"], r["selections"], r["correct"]) for r in human] == [
        ("yellow left_of green", 1, 1)
    ]


def test_a_relational_task_stays_answerable_after_a_plain_model_takes_over(
    client: TestClient,
    player: dict[str, str],
    services: Services,
    relational_model: IdentificationModel,
) -> None:
    task = describe_task(client, player)
    made = post(client, player, task, ["on", "green"]).json()
    serve_fitted(services, relational=False)  # e.g. a retrain on plain data only
    reader = {"X-Player-Token": client.post("/api/players", json={}).json()["token"]}
    answer = {"task_id": made["task_id"], "outcome": "selected",
              "selected": [task["target"]["id"]], "client_id": str(uuid.uuid4())}
    first = client.post("/api/selections", headers=reader, json=answer)
    assert first.status_code == 201
    assert first.json()["model_guess"] is None  # the plain model cannot read 'on'
    assert client.post("/api/selections", headers=reader, json=answer).status_code == 200
    # Ranking tasks by the model's disagreement skips the task instead of failing.
    assert client.get("/api/tasks/next", headers=reader).status_code == 200
    assert client.get("/api/tasks/next", headers=player).status_code == 200
