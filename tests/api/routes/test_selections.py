"""POST /api/selections: stored once, validated, target distribution derivable."""

from __future__ import annotations

import uuid
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from sqlalchemy import func, select

from annotation_db.models import Selection
from annotation_db.training import selection_target
from backend.api import errors
from backend.api.main import create_app
from backend.api.schemas import SelectionCreate, SelectionOut
from backend.identification.dataset import TARGET_FLOOR
from backend.identification.model import IdentificationModel
from backend.services.bootstrap import Services
from backend.services.registry import ServedModel
from backend.settings import Settings


def count(services: Services) -> int:
    with services.factory() as session:
        return session.scalar(select(func.count()).select_from(Selection)) or 0


def next_task(client: TestClient, player: dict[str, str]) -> dict[str, Any]:
    return client.get("/api/tasks/next", headers=player).json()


def post(client: TestClient, player: dict[str, str], **body: Any) -> Any:
    body.setdefault("client_id", str(uuid.uuid4()))
    return client.post("/api/selections", headers=player, json=body)


def test_submit_stores_the_selection_with_the_papers_target(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    task = next_task(client, player)
    ids = [o["id"] for o in task["objects"]]
    response = post(client, player, task_id=task["task_id"], outcome="selected", selected=ids[:2])
    assert response.status_code == 201
    body = response.json()
    SelectionOut.model_validate(body)  # the documented response model
    assert body["duplicate"] is False
    assert body["progress"] == {"done": 1, "goal": 30}
    guess = body["model_guess"]
    assert set(guess["probabilities"]) == set(ids)
    assert guess["object_id"] == max(guess["probabilities"], key=guess["probabilities"].get)
    with services.factory() as session:
        row = session.get(Selection, body["selection_id"])
        assert row is not None and row.selected == ids[:2] and not row.synthetic
        target = selection_target(session, row.id)
    n = len(ids)
    expected = np.full(n, TARGET_FLOOR)
    expected[:2] = (1 - TARGET_FLOOR * (n - 2)) / 2
    np.testing.assert_allclose(target, expected)


def test_repeated_client_id_is_stored_once_and_answered_with_the_first(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    task = next_task(client, player)
    first_object = task["objects"][0]["id"]
    client_id = str(uuid.uuid4())
    before = count(services)
    first = post(
        client,
        player,
        task_id=task["task_id"],
        outcome="selected",
        selected=[first_object],
        client_id=client_id,
    )
    again = post(client, player, task_id=task["task_id"], outcome="none", client_id=client_id)
    assert first.status_code == 201 and again.status_code == 200
    assert again.json()["duplicate"] is True
    assert again.json()["selection_id"] == first.json()["selection_id"]
    assert count(services) == before + 1


def test_client_id_of_another_player_is_a_conflict(
    client: TestClient, player: dict[str, str]
) -> None:
    task = next_task(client, player)
    client_id = str(uuid.uuid4())
    assert (
        post(
            client, player, task_id=task["task_id"], outcome="skip", client_id=client_id
        ).status_code
        == 201
    )
    other = {"X-Player-Token": client.post("/api/players").json()["token"]}
    response = post(client, other, task_id=task["task_id"], outcome="skip", client_id=client_id)
    assert response.status_code == 409
    assert response.json()["detail"] == errors.CLIENT_ID_CONFLICT


def test_unknown_object_is_refused_and_nothing_stored(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    task = next_task(client, player)
    before = count(services)
    response = post(
        client,
        player,
        task_id=task["task_id"],
        outcome="selected",
        selected=[task["objects"][0]["id"], "zz"],
    )
    assert response.status_code == 422
    assert response.json()["detail"].startswith("selected names object(s) zz")
    assert count(services) == before


def test_unknown_task_is_404_and_nothing_stored(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    before = count(services)
    response = post(client, player, task_id=999_999, outcome="skip")
    assert response.status_code == 404
    assert response.json()["detail"] == errors.TASK_NOT_FOUND
    assert count(services) == before


@pytest.mark.parametrize(
    ("outcome", "selected", "message"),
    [
        ("selected", [], errors.SELECTED_REQUIRED),
        ("none", ["a"], errors.SELECTED_FORBIDDEN.format(outcome="none")),
        ("skip", ["a"], errors.SELECTED_FORBIDDEN.format(outcome="skip")),
    ],
)
def test_selected_must_match_the_outcome(
    client: TestClient,
    player: dict[str, str],
    services: Services,
    outcome: str,
    selected: list[str],
    message: str,
) -> None:
    task = next_task(client, player)
    before = count(services)
    response = post(client, player, task_id=task["task_id"], outcome=outcome, selected=selected)
    assert response.status_code == 422
    assert message in response.json()["detail"]
    assert count(services) == before


def test_none_and_skip_are_stored_but_not_trained_on(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    from annotation_db.training import training_snapshot

    for outcome in ("none", "skip"):
        task = next_task(client, player)
        assert post(client, player, task_id=task["task_id"], outcome=outcome).status_code == 201
    with services.factory() as session:
        stored = session.scalars(select(Selection.outcome).where(Selection.synthetic.is_(False)))
        assert sorted(stored) == ["none", "skip"]
        assert len(training_snapshot(session, include_synthetic=False).dataset) == 0


def test_needs_a_player_token(client: TestClient) -> None:
    response = client.post(
        "/api/selections", json={"task_id": 1, "outcome": "skip", "client_id": str(uuid.uuid4())}
    )
    assert response.status_code == 401


def test_an_overlong_player_token_is_422_and_a_bad_body_stores_nothing(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    body = {"task_id": 1, "outcome": "skip", "client_id": str(uuid.uuid4())}
    long_token = client.post("/api/selections", headers={"X-Player-Token": "t" * 201}, json=body)
    assert long_token.status_code == 422
    assert "x-player-token" in long_token.json()["detail"]
    before = count(services)
    for content in (b"", b"{not json", b'{"task_id": 1, "outcome": "skip"}'):
        response = client.post(
            "/api/selections",
            headers={**player, "content-type": "application/json"},
            content=content,
        )
        assert response.status_code == 422
        assert response.json()["detail"].startswith("invalid request: ")
    assert count(services) == before


def test_the_answer_is_json_of_the_documented_shape_with_the_guess_of_each_version(
    client: TestClient, player: dict[str, str], services: Services
) -> None:
    task = next_task(client, player)
    first = post(client, player, task_id=task["task_id"], outcome="none")
    assert first.headers["content-type"] == "application/json"
    assert SelectionOut.model_validate_json(first.content).duplicate is False
    served = services.registry.current
    assert served is not None
    env = services.catalog.environments[task["environment_id"]].environment
    symbols = services.catalog.tasks[task["task_id"]].symbols
    expected = served.model.predict_proba(env, symbols)
    guess = first.json()["model_guess"]["probabilities"]
    np.testing.assert_allclose([guess[o] for o in env.object_ids], expected)
    # A new version answers with its own guess, not the one cached for the old.
    flipped = ServedModel("other", IdentificationModel(l2=1e6).fit(_seed_dataset(services)))
    services.registry.swap(flipped)
    again = post(client, player, task_id=task["task_id"], outcome="none").json()
    guess = again["model_guess"]["probabilities"]
    np.testing.assert_allclose(
        [guess[o] for o in env.object_ids], flipped.model.predict_proba(env, symbols)
    )
    assert not np.allclose([guess[o] for o in env.object_ids], expected)


def _seed_dataset(services: Services) -> Any:
    from annotation_db.training import training_snapshot

    with services.factory() as session:
        return training_snapshot(session, include_synthetic=True).dataset


def test_openapi_documents_the_submit_body_and_the_player_token(client: TestClient) -> None:
    operation = client.get("/openapi.json").json()["paths"]["/api/selections"]["post"]
    schema = operation["requestBody"]["content"]["application/json"]["schema"]
    assert operation["requestBody"]["required"] is True
    assert schema["title"] == "SelectionCreate"
    assert set(schema["properties"]) == set(SelectionCreate.model_fields)
    assert [p["name"] for p in operation["parameters"]] == ["x-player-token"]
    assert set(operation["responses"]) >= {"200", "201"}


def _players(client: TestClient, n: int) -> list[dict[str, str]]:
    return [{"X-Player-Token": client.post("/api/players").json()["token"]} for _ in range(n)]


def test_one_address_shares_one_submit_limit_and_refused_submits_store_nothing(
    settings_for: Callable[..., Settings],
) -> None:
    settings = settings_for(submit_rate_per_address_per_minute=5)
    app = create_app(settings)
    with TestClient(app, client=("10.0.0.1", 5000)) as client:
        services = client.app.state.services  # type: ignore[attr-defined]
        task_id = next(iter(services.catalog.tasks))
        before = count(services)
        answers = [
            post(client, p, task_id=task_id, outcome="none") for p in _players(client, 4) * 2
        ]
        codes = [a.status_code for a in answers]
        assert codes == [201] * 5 + [429] * 3
        refused = answers[5]
        assert refused.json()["detail"] == errors.ADDRESS_RATE_LIMITED.format(
            seconds=refused.headers["Retry-After"]
        )
        assert int(refused.headers["Retry-After"]) >= 1
        assert count(services) == before + 5
        other = TestClient(app, client=("10.0.0.2", 5000))  # shares the running app
        [newcomer] = _players(other, 1)
        assert post(other, newcomer, task_id=task_id, outcome="none").status_code == 201
        assert count(services) == before + 6


def test_a_stored_submit_is_answered_again_when_its_address_is_over_the_limit(
    settings_for: Callable[..., Settings],
) -> None:
    with TestClient(create_app(settings_for(submit_rate_per_address_per_minute=1))) as client:
        services = client.app.state.services  # type: ignore[attr-defined]
        task_id = next(iter(services.catalog.tasks))
        [player] = _players(client, 1)
        first = post(client, player, task_id=task_id, outcome="none", client_id="retry-0001")
        assert first.status_code == 201
        assert post(client, player, task_id=task_id, outcome="none").status_code == 429
        again = post(client, player, task_id=task_id, outcome="none", client_id="retry-0001")
        assert again.status_code == 200
        assert again.json()["duplicate"] is True
        assert again.json()["selection_id"] == first.json()["selection_id"]


def test_a_submit_the_address_refuses_does_not_count_against_the_player(
    settings_for: Callable[..., Settings],
) -> None:
    settings = settings_for(submit_rate_per_minute=2, submit_rate_per_address_per_minute=2)
    app = create_app(settings)
    with TestClient(app, client=("10.0.0.1", 5000)) as crowded:
        task_id = next(iter(crowded.app.state.services.catalog.tasks))  # type: ignore[attr-defined]
        first, second = _players(crowded, 2)
        assert post(crowded, first, task_id=task_id, outcome="none").status_code == 201
        assert post(crowded, second, task_id=task_id, outcome="none").status_code == 201
        for _ in range(3):  # the address is full: refused, and not charged to the player
            assert post(crowded, second, task_id=task_id, outcome="none").status_code == 429
        elsewhere = TestClient(app, client=("10.0.0.2", 5000))
        assert post(elsewhere, second, task_id=task_id, outcome="none").status_code == 201
        assert post(elsewhere, second, task_id=task_id, outcome="none").status_code == 429


@pytest.mark.parametrize("bad", ["0", "-5", "many"])
def test_the_address_limit_setting_is_validated(
    bad: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("DEIXIS_SUBMIT_RATE_PER_ADDRESS_PER_MINUTE", bad)
    with pytest.raises(ValidationError, match="submit_rate_per_address_per_minute"):
        Settings()
    monkeypatch.setenv("DEIXIS_SUBMIT_RATE_PER_ADDRESS_PER_MINUTE", "1")
    assert Settings().submit_rate_per_address_per_minute == 1
