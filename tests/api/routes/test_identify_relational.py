"""POST /identify with relational descriptions on the app seeded from the simulator.

The real app on a real SQLite store, seeded from the ``sim`` source (the 22 paper and the 6
relational environments, their tasks and synthetic answers); its first model is trained on that
store. The tests run in file order on one app: the last one retrains it on human answers only.
"""

from __future__ import annotations

import base64
import shutil
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.api import errors
from backend.api.main import create_app
from backend.identification.lexicon import load_lexicon
from backend.services.bootstrap import Services
from backend.settings import Settings
from sim.seed import seed_descriptions

ADMIN = {"Authorization": "Bearer " + "relational-admin-token-0123"}
RELATIONS = set(load_lexicon().relations)
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def client(seed_data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """The app on a store seeded from the simulator's seed data (its cache copied, not rebuilt)."""
    data_dir = tmp_path_factory.mktemp("identify-relational") / "data"
    shutil.copytree(seed_data_dir, data_dir)
    settings = Settings(
        data_dir=data_dir,
        seed_source="sim",
        admin_token=ADMIN["Authorization"].split()[1],
        submit_rate_per_minute=10_000,
        gold_share=0.0,
        auto_retrain_every=0,
    )
    with TestClient(create_app(settings)) as test_client:
        yield test_client


@pytest.fixture(scope="module")
def services(client: TestClient) -> Services:
    """The running app's services."""
    return client.app.state.services  # type: ignore[attr-defined]


def _identify(client: TestClient, env: str, text: str) -> dict:
    response = client.post("/identify", json={"description": text, "environment_id": env})
    assert response.status_code == 200, response.text
    return response.json()


def _best(body: dict) -> tuple[str, float]:
    best = max(body["objects"], key=lambda o: o["probability"])
    return best["id"], best["probability"]


def test_red_left_of_blue_puts_most_mass_on_the_red_block_left_of_the_blue_one(
    client: TestClient, services: Services
) -> None:
    # r1: red a, b, c, d in a row from left to right; blue e behind c. Left of e (within
    # reach of "left of") is b.
    body = _identify(client, "r1", "red left_of blue")
    env = services.catalog.environments["r1"].environment
    probabilities = np.array([o["probability"] for o in body["objects"]])
    assert [o["id"] for o in body["objects"]] == list(env.object_ids)
    np.testing.assert_allclose(probabilities.sum(), 1.0)
    served = services.registry.current
    assert served is not None and body["model_version"] == served.version
    np.testing.assert_allclose(probabilities, served.model.predict_proba(env, "red left_of blue"))
    best, p = _best(body)
    assert best == "b" and p > 0.5
    assert all({"red", "left_of"} <= set(o["contributions"]) for o in body["objects"])
    assert _best(_identify(client, "r1", "red right_of blue"))[0] == "d"


def test_stacks_are_stored_split_and_on_finds_the_upper_block(client: TestClient) -> None:
    # r2: yellow b stands on green a, yellow e on blue d.
    body = _identify(client, "r2", "yellow on green")
    assert sorted(o["id"] for o in body["objects"]) == list("abcdef")
    best, p = _best(body)
    assert best == "b" and p > 0.5
    assert _best(_identify(client, "r2", "on blue"))[0] == "e"


def test_plain_descriptions_still_work_on_the_paper_environments(client: TestClient) -> None:
    body = _identify(client, "e1_1", "green")
    assert 0.99 < sum(o["probability"] for o in body["objects"]) < 1.01


def test_the_lexicon_lists_the_served_models_relations(client: TestClient) -> None:
    body = client.get("/api/lexicon").json()
    assert set(body["relations"]) == RELATIONS
    assert "left_of" not in body["symbols"]


def test_a_malformed_relational_description_is_422(client: TestClient) -> None:
    response = client.post("/identify", json={"description": "red on", "environment_id": "r2"})
    assert response.status_code == 422
    assert "needs landmark words" in response.json()["detail"]


def _png_base64(image: np.ndarray) -> str:
    ok, buffer = cv2.imencode(".png", image)
    assert ok
    return base64.b64encode(buffer.tobytes()).decode()


def _red_blue_red_image() -> str:
    """A BGR image (no depth) of a red, a blue and a red square in a row, left to right."""
    image = np.full((120, 240, 3), 160, np.uint8)
    for x, colour in ((20, (0, 0, 200)), (105, (200, 0, 0)), (190, (0, 0, 200))):
        image[40:80, x : x + 30] = colour
    return _png_base64(image)


def test_an_image_without_depth_is_read_with_the_2d_fallback_of_the_relations(
    client: TestClient, services: Services
) -> None:
    served = services.registry.current
    assert served is not None and "left_of" in served.model.relation_fallback_
    image = _red_blue_red_image()
    for text, expected in (("red left_of blue", "o1"), ("red right_of blue", "o3")):
        response = client.post("/identify", json={"description": text, "image": image})
        assert response.status_code == 200, response.text
        body = response.json()
        assert [o["id"] for o in body["objects"]] == ["o1", "o2", "o3"]
        probabilities = {o["id"]: o["probability"] for o in body["objects"]}
        assert sum(probabilities.values()) == pytest.approx(1.0)
        best, p = _best(body)
        assert best == expected and p > 0.5
        assert probabilities["o2"] < 0.1  # the blue landmark is not red
    # `on` reads the 2D stack features: a yellow square standing on a wider green one, the
    # objects given by a label image (touching regions would be one object without it).
    stacked = np.full((120, 240, 3), 160, np.uint8)
    labels = np.zeros((120, 240), np.uint8)
    for label, rows, cols, colour in (
        (1, slice(70, 100), slice(20, 80), (0, 160, 0)),  # green, wide (BGR)
        (2, slice(45, 70), slice(35, 65), (0, 210, 230)),  # yellow, on top of it
        (3, slice(75, 100), slice(150, 175), (0, 210, 230)),  # yellow, on the table
    ):
        stacked[rows, cols] = colour
        labels[rows, cols] = label
    body = {"description": "yellow on green", "image": _png_base64(stacked),
            "labels": _png_base64(labels)}
    response = client.post("/identify", json=body)
    assert response.status_code == 200, response.text
    on_green = {o["id"]: o["probability"] for o in response.json()["objects"]}
    alone = client.post("/identify", json={**body, "description": "yellow"}).json()["objects"]
    yellow = {o["id"]: o["probability"] for o in alone}
    assert _best(response.json())[0] == "o2"  # the yellow square on the green one
    assert on_green["o2"] > 0.5 and on_green["o2"] > 2 * on_green["o3"]
    assert on_green["o2"] / on_green["o3"] > 2 * yellow["o2"] / yellow["o3"]  # the relation did it


def _answer_relational_tasks_of(client: TestClient, env_id: str, services: Services) -> int:
    """A human player answers every relational task of ``env_id`` with its intended block."""
    player = client.post("/api/players", json={"display_name": "relational tester"}).json()
    headers = {"X-Player-Token": player["token"]}
    intended = {d.text: d.intended for d in seed_descriptions()[env_id]}
    tasks = [
        t
        for t in services.catalog.tasks.values()
        if t.environment_id == env_id and RELATIONS & set(t.symbols)
    ]
    for k, task in enumerate(tasks):
        answer = {
            "task_id": task.id,
            "outcome": "selected",
            "selected": [intended[task.description]],
            "client_id": f"relational-{env_id}-{k:04d}",
        }
        response = client.post("/api/selections", json=answer, headers=headers)
        assert response.status_code in (200, 201), response.text
    return len(tasks)


def _retrain(client: TestClient, include_synthetic: bool) -> str:
    job = client.post(
        "/api/admin/retrain", json={"include_synthetic": include_synthetic}, headers=ADMIN
    ).json()["job_id"]
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        state = client.get(f"/api/admin/retrain/{job}", headers=ADMIN).json()
        if state["state"] in ("done", "failed"):
            assert state["state"] == "done", state
            return str(state["model_version"])
        time.sleep(0.1)
    raise AssertionError(f"retrain job {job} did not finish")


def test_human_relational_answers_train_relations_and_unlearned_ones_are_422(
    client: TestClient, services: Services
) -> None:
    answered = _answer_relational_tasks_of(client, "r1", services)
    assert answered == 8
    version = _retrain(client, include_synthetic=False)  # the human answers alone
    served = services.registry.current
    assert served is not None and served.version == version
    assert served.model.n_identifications_ == answered
    # r1's descriptions use left_of, right_of, behind and in_front_of, never on or next_to.
    assert set(served.model.lexicon_.relations) == {"left_of", "right_of", "behind", "in_front_of"}
    assert _best(_identify(client, "r1", "left_of blue"))[0] == "b"
    response = client.post(
        "/identify", json={"description": "yellow on green", "environment_id": "r2"}
    )
    assert response.status_code == 422
    detail = response.json()["detail"]
    assert detail.startswith(errors.UNKNOWN_SYMBOL_PREFIX) and "'on'" in detail
    assert set(client.get("/api/lexicon").json()["relations"]) == set(
        served.model.lexicon_.relations
    )
