"""Access: the admin token (refused without it, compared in constant time, never logged), one
player cannot touch another's selections, and CORS is closed by default."""

from __future__ import annotations

import hmac
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

import backend.services.admin_token as admin_token_module
from backend.api.main import create_app
from backend.bench.reliability import LiveServer, make_players

from .conftest import ADMIN_TOKEN, app_settings

ADMIN_ROUTES = [
    ("GET", "/api/admin/stats", None),
    ("GET", "/api/admin/models", None),
    ("GET", "/api/admin/export?format=jsonl", None),
    ("GET", "/api/admin/export?format=csv", None),
    ("GET", "/api/admin/retrain/1", None),
    ("POST", "/api/admin/retrain", {"include_synthetic": True}),
    ("POST", "/api/admin/import", None),
    ("GET", "/api/admin/description-stats", None),
    ("POST", "/api/admin/generated-tasks", None),
]
WRONG_TOKENS = [
    ADMIN_TOKEN[:-1],  # a prefix
    ADMIN_TOKEN + "x",  # longer
    ADMIN_TOKEN[:-1] + ("A" if ADMIN_TOKEN[-1] != "A" else "B"),  # last character differs
    ADMIN_TOKEN.upper() if ADMIN_TOKEN.upper() != ADMIN_TOKEN else ADMIN_TOKEN.lower(),
    "x" * len(ADMIN_TOKEN),
    "é" * 10,
]


def _call(client: Any, method: str, path: str, body: Any, headers: dict[str, Any]) -> Any:
    return client.request(method, path, json=body, headers=headers)


@pytest.mark.parametrize(("method", "path", "body"), ADMIN_ROUTES)
def test_admin_routes_refuse_without_the_token_and_with_a_wrong_one(
    client: TestClient, player: dict[str, str], method: str, path: str, body: Any,
    counts: Callable[[], dict[str, int]],
) -> None:
    before = counts()
    assert _call(client, method, path, body, {}).status_code == 401
    assert _call(client, method, path, body, {"Authorization": "Basic abc"}).status_code == 401
    assert _call(client, method, path, body, player).status_code == 401  # a player is no admin
    bearer_player = {"Authorization": f"Bearer {player['X-Player-Token']}"}
    assert _call(client, method, path, body, bearer_player).status_code == 403
    for wrong in WRONG_TOKENS:
        header = f"Bearer {wrong}".encode()  # bytes: the non-ASCII one goes out as UTF-8
        response = _call(client, method, path, body, {"Authorization": header})
        assert response.status_code in (400, 403), (wrong, response.status_code)
        assert ADMIN_TOKEN not in response.text and wrong not in response.text
    assert counts() == before  # no refused call queued a job or imported a line
    right = _call(client, method, path, body, {"Authorization": f"Bearer {ADMIN_TOKEN}"})
    assert right.status_code not in (401, 403)


def test_the_admin_token_goes_through_a_constant_time_comparison(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[tuple[bytes, bytes]] = []
    real = hmac.compare_digest

    def spy(a: Any, b: Any) -> bool:
        calls.append((a, b))
        return real(a, b)

    monkeypatch.setattr(admin_token_module.hmac, "compare_digest", spy)
    wrong = ADMIN_TOKEN[:-1] + "?"
    assert client.get("/api/admin/stats", headers={"Authorization": f"Bearer {wrong}"}
                      ).status_code == 403
    assert client.get("/api/admin/stats", headers={"Authorization": f"Bearer {ADMIN_TOKEN}"}
                      ).status_code == 200
    assert calls == [(wrong.encode(), ADMIN_TOKEN.encode()),
                     (ADMIN_TOKEN.encode(), ADMIN_TOKEN.encode())]


def test_tokens_never_appear_in_the_server_log(live_server: Callable[..., LiveServer]) -> None:
    server = live_server()
    [player] = make_players(server.url, 1)
    with httpx.Client(base_url=server.url, timeout=30) as client:
        for method, path, body in ADMIN_ROUTES[:3]:
            assert _call(client, method, path, body, server.admin_headers()).status_code == 200
            wrong = {"Authorization": f"Bearer {ADMIN_TOKEN}-wrong"}
            assert _call(client, method, path, body, wrong).status_code == 403
        body = {"task_id": player.task_id, "outcome": "none", "client_id": uuid.uuid4().hex}
        assert client.post("/api/selections", json=body, headers=player.headers()
                           ).status_code == 201
    server.stop()
    log = server.log_text()
    assert "GET /api/admin/stats" in log  # the access log was on, so tokens had a chance
    assert ADMIN_TOKEN not in log
    assert player.token not in log


def test_a_player_cannot_change_or_read_another_players_selection(
    client: TestClient, player: dict[str, str], admin: dict[str, str]
) -> None:
    other = {"X-Player-Token": client.post("/api/players", json={}).json()["token"]}
    task = client.get("/api/tasks/next", headers=player).json()
    objects = [o["id"] for o in task["objects"]]
    client_id = uuid.uuid4().hex
    mine = {"task_id": task["task_id"], "outcome": "selected", "selected": objects[:1],
            "client_id": client_id}
    assert client.post("/api/selections", json=mine, headers=player).status_code == 201
    theirs = {**mine, "selected": objects[-1:], "outcome": "selected"}
    assert client.post("/api/selections", json=theirs, headers=other).status_code == 409
    skip = {"task_id": task["task_id"], "outcome": "skip", "client_id": client_id}
    assert client.post("/api/selections", json=skip, headers=other).status_code == 409
    rows = [r for r in client.get("/api/admin/export", headers=admin).text.splitlines()
            if client_id in r]
    assert len(rows) == 1 and f'"selected": ["{objects[0]}"]' in rows[0].replace('":["', '": ["')
    seen = client.get("/api/tasks/next", headers=other).json()
    assert set(seen) == {"task_id", "environment_id", "description", "image_url", "image_width",
                         "image_height", "objects", "progress"}  # no one's answers
    assert client.get("/api/admin/export", headers=other).status_code == 401


def test_cors_is_closed_by_default(client: TestClient, data_dir: Path) -> None:
    evil = {"Origin": "http://evil.example"}
    preflight = {**evil, "Access-Control-Request-Method": "POST",
                 "Access-Control-Request-Headers": "content-type,x-player-token"}
    assert "access-control-allow-origin" not in client.get("/health", headers=evil).headers
    assert "access-control-allow-origin" not in client.options("/api/selections",
                                                               headers=preflight).headers
    opened = app_settings(data_dir, cors_origins=["http://game.example"])
    with TestClient(create_app(opened)) as configured:
        allowed = configured.get("/health", headers={"Origin": "http://game.example"})
        assert allowed.headers["access-control-allow-origin"] == "http://game.example"
        assert "access-control-allow-origin" not in configured.get("/health",
                                                                   headers=evil).headers
