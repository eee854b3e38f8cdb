"""Abuse limits: body size (413), submit rate per player (429), players per client (429)."""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable

from fastapi.testclient import TestClient
from sqlalchemy import func, select

from annotation_db.models import Selection
from backend.api import errors
from backend.api.limits import RateLimiter
from backend.api.main import create_app
from backend.settings import Settings

SettingsFor = Callable[..., Settings]


def test_oversized_body_is_413_and_nothing_stored(settings_for: SettingsFor) -> None:
    settings = settings_for(max_body_bytes=2048)
    with TestClient(create_app(settings)) as client:
        response = client.post("/identify", json={"description": "left", "image": "A" * 4096})
        assert response.status_code == 413
        assert response.json()["detail"] == errors.BODY_TOO_LARGE.format(limit=2048)
        streamed = client.post(
            "/api/players", content=iter([b'{"display_name": "', b"x" * 4096, b'"}'])
        )
        assert streamed.status_code == 413
        assert (
            client.post(
                "/identify", json={"description": "left", "environment_id": "fx1"}
            ).status_code
            == 200
        )


def test_submits_beyond_the_rate_are_429_and_not_stored(settings_for: SettingsFor) -> None:
    settings = settings_for(submit_rate_per_minute=3)
    with TestClient(create_app(settings)) as client:
        services = client.app.state.services  # type: ignore[attr-defined]
        player = {"X-Player-Token": client.post("/api/players").json()["token"]}
        codes = []
        for task_id in list(services.catalog.tasks)[:5]:
            body = {"task_id": task_id, "outcome": "skip", "client_id": str(uuid.uuid4())}
            codes.append(client.post("/api/selections", headers=player, json=body).status_code)
        assert codes == [201, 201, 201, 429, 429]
        with services.factory() as session:
            human = select(func.count()).select_from(Selection).where(~Selection.synthetic)
            assert session.scalar(human) == 3


def test_rate_limiter_window_and_keys() -> None:
    limiter = RateLimiter(limit=2, window=0.2)
    assert [limiter.retry_after("a") for _ in range(3)][:2] == [0, 0]
    assert limiter.retry_after("a") >= 1
    assert limiter.retry_after("b") == 0
    time.sleep(0.25)
    assert limiter.retry_after("a") == 0


def test_cors_is_closed_by_default(client: TestClient) -> None:
    response = client.options(
        "/identify",
        headers={"Origin": "https://evil.example", "Access-Control-Request-Method": "POST"},
    )
    assert "access-control-allow-origin" not in response.headers
    plain = client.get("/health", headers={"Origin": "https://evil.example"})
    assert "access-control-allow-origin" not in plain.headers


def test_openapi_documents_errors_as_the_app_sends_them(client: TestClient) -> None:
    schema = client.get("/openapi.json").json()
    error = schema["components"]["schemas"]["HTTPValidationError"]
    assert error["properties"]["detail"]["type"] == "string"
    assert all(
        "4XX" in op["responses"] for path in schema["paths"].values() for op in path.values()
    )
    assert client.get("/docs").status_code == 200


def test_deeply_nested_json_is_a_client_error(client: TestClient) -> None:
    body = '{"description": "left", "scene": ' + "[" * 100_000 + "]" * 100_000 + "}"
    response = client.post("/identify", content=body, headers={"content-type": "application/json"})
    assert 400 <= response.status_code < 500
    assert isinstance(response.json()["detail"], str)
