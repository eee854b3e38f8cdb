"""Players submitting at once against one real server: exactly once, no 5xx; the rate limit."""

from __future__ import annotations

import uuid
from collections.abc import Callable

import httpx

from backend.bench.reliability import (
    LiveServer,
    audit,
    make_players,
    stored_client_ids,
    submit_load,
)


def test_ten_players_submitting_store_each_acknowledged_selection_exactly_once(
    live_server: Callable[..., LiveServer],
) -> None:
    server = live_server()
    players = make_players(server.url, 10)
    before = sum(stored_client_ids(server.db_path).values())
    log = submit_load(server.url, players, 3.0)
    server.stop()
    found = audit(server.db_path, log)
    print(f"10 players, 3 s: {log.rate():.0f} submits/s, p99 {log.p99_ms():.0f} ms, "
          f"{len(log.acknowledged)} acknowledged")
    assert len(log.acknowledged) >= 20
    assert log.server_errors == 0 and set(log.statuses) == {201}
    assert found.integrity == ["ok"]
    assert found.lost == 0 and found.duplicated == 0
    assert found.unacknowledged == 0  # every submit got its answer before the load ended
    assert sum(stored_client_ids(server.db_path).values()) - before == len(log.acknowledged)


def test_one_client_flooding_gets_429_and_nothing_past_the_limit_is_stored(
    live_server: Callable[..., LiveServer],
) -> None:
    limit = 15
    server = live_server(submit_rate_per_minute=limit)
    [player] = make_players(server.url, 1)
    sent = [f"flood-{uuid.uuid4().hex}" for _ in range(40)]
    statuses = []
    with httpx.Client(base_url=server.url, timeout=30) as client:
        for client_id in sent:
            body = {"task_id": player.task_id, "outcome": "none", "client_id": client_id}
            response = client.post("/api/selections", json=body, headers=player.headers())
            statuses.append(response.status_code)
            if response.status_code == 429:
                assert int(response.headers["Retry-After"]) >= 1
                assert "detail" in response.json()
        other = make_players(server.url, 1)[0]  # another player is not limited by the flood
        body = {"task_id": other.task_id, "outcome": "none", "client_id": uuid.uuid4().hex}
        assert client.post("/api/selections", json=body, headers=other.headers()).status_code == 201
    stored = stored_client_ids(server.db_path)
    assert statuses == [201] * limit + [429] * (len(sent) - limit)
    assert [c for c in sent if stored[c]] == sent[:limit]
    # New players: 30 a minute from one address (the load's players came from 127.0.0.2).
    with httpx.Client(base_url=server.url, timeout=30) as client:
        created = [client.post("/api/players", json={}).status_code for _ in range(35)]
    assert created == [201] * 30 + [429] * 5
