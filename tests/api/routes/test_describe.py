"""POST /describe: stored environments, scenes, methods, listeners, errors.

The app, services and store are the real ones; the router is gathered in ``backend/api/main.py``.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.api import errors
from backend.api.describe_schemas import DescribeResponse
from backend.api.main import create_app
from backend.identification.describe import describe
from backend.identification.pragmatics import rsa_describe
from backend.services.bootstrap import Services
from backend.settings import Settings


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    """A TestClient of the app with the /describe router."""
    app = create_app(settings)
    with TestClient(app) as test_client:
        yield test_client


def test_stored_environment_gives_the_exact_search_best_first(
    client: TestClient, services: Services
) -> None:
    response = client.post(
        "/describe", json={"environment_id": "fx1", "target": "b", "max_symbols": 2, "top_k": 3}
    )
    assert response.status_code == 200, response.text
    body = response.json()
    DescribeResponse.model_validate(body)
    served = services.registry.current
    assert served is not None and body["model_version"] == served.version
    env = services.catalog.environments["fx1"].environment
    expected = describe(served.model, env, "b", 2, 3)
    assert [d["description"] for d in body["descriptions"]] == [e.text for e in expected]
    np.testing.assert_allclose(
        [d["probability"] for d in body["descriptions"]],
        [e.probability for e in expected],
        atol=1e-6,
    )
    assert all(len(d["description"].split()) <= 2 for d in body["descriptions"])
    # fx1 is red, green, blue from left to right: the middle block is best called green
    assert "green" in body["descriptions"][0]["description"].split()
    assert body["descriptions"][0]["singles_out"] is True


def test_rsa_and_pragmatic_listener_are_selectable(client: TestClient, services: Services) -> None:
    served = services.registry.current
    assert served is not None
    env = services.catalog.environments["fx1"].environment
    rsa = client.post("/describe", json={"environment_id": "fx1", "target": "a", "method": "rsa"})
    assert rsa.status_code == 200
    expected = [d.text for d in rsa_describe(served.model, env, "a")]
    assert [d["description"] for d in rsa.json()["descriptions"]] == expected
    pragmatic = client.post(
        "/describe",
        json={"environment_id": "fx1", "target": "a", "listener": "pragmatic", "top_k": 50},
    )
    assert pragmatic.status_code == 200 and pragmatic.json()["listener"] == "pragmatic"
    literal = client.post("/describe", json={"environment_id": "fx1", "target": "a", "top_k": 50})
    by_text = {d["description"]: d["probability"] for d in literal.json()["descriptions"]}
    shared = [d for d in pragmatic.json()["descriptions"] if d["description"] in by_text]
    assert shared and any(abs(d["probability"] - by_text[d["description"]]) > 1e-6 for d in shared)


@pytest.mark.parametrize(
    ("body", "status", "needle"),
    [
        (
            {"environment_id": "zz", "target": "a"},
            422,
            errors.ENVIRONMENT_NOT_FOUND.format(id="zz"),
        ),
        ({"environment_id": "fx1", "target": "q"}, 422, "target 'q' is not an object"),
        ({"target": "a"}, 422, "exactly one of 'environment_id' or 'scene'"),
        ({"environment_id": "fx1", "target": "a", "max_symbols": 5}, 422, "max_symbols"),
        ({"environment_id": "fx1", "target": "a", "listener": "odd"}, 422, "listener"),
        ({"environment_id": "fx1", "target": "a", "extra": 1}, 422, "extra"),
        ({"scene": {"blocks": []}, "target": "a"}, 422, "invalid scene"),
    ],
)
def test_bad_requests_are_422_with_a_reason(
    client: TestClient, body: dict, status: int, needle: str
) -> None:
    response = client.post("/describe", json=body)
    assert response.status_code == status
    assert needle in response.json()["detail"]


def test_scene_is_rendered_and_its_block_described(client: TestClient) -> None:
    scene = {
        "blocks": [
            {"id": "r", "color": "red", "size": [0.05, 0.05, 0.05], "position": [-0.15, 0.0]},
            {"id": "g", "color": "green", "size": [0.05, 0.05, 0.05], "position": [0.0, 0.0]},
            {"id": "b", "color": "blue", "size": [0.05, 0.05, 0.05], "position": [0.15, 0.0]},
        ]
    }
    response = client.post("/describe", json={"scene": scene, "target": "b"})
    assert response.status_code == 200, response.text
    best = response.json()["descriptions"][0]
    assert best["singles_out"] and best["probability"] > 0.5


def test_without_a_model_it_is_409(tmp_path) -> None:
    settings = Settings(data_dir=tmp_path / "empty", seed_source="none", admin_token="t" * 24)
    app = create_app(settings)
    with TestClient(app) as empty:
        response = empty.post("/describe", json={"environment_id": "fx1", "target": "a"})
    assert response.status_code == 409
    assert response.json()["detail"] == errors.NO_MODEL
