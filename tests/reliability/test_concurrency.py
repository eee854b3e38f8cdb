"""Players submitting at once against one real server: exactly once, no 5xx; the rate limit."""

from __future__ import annotations

import asyncio
import uuid
from collections.abc import Callable

import httpx

from backend.bench.reliability import (
    LiveServer,
    Player,
    RawConnection,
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
    racers = _race_one_client_id(server.url, players[:2], copies=20)
    server.stop()
    found = audit(server.db_path, log)
    print(f"10 players, 3 s: {log.rate():.0f} submits/s, p99 {log.p99_ms():.0f} ms, "
          f"{len(log.acknowledged)} acknowledged")
    assert len(log.acknowledged) >= 20
    assert log.server_errors == 0 and set(log.statuses) == {201}
    assert found.integrity == ["ok"]
    assert found.lost == 0 and found.duplicated == 0
    assert found.unacknowledged == 0  # every submit got its answer before the load ended
    assert sum(stored_client_ids(server.db_path).values()) - before == len(log.acknowledged) + 1
    client_id, statuses = racers
    assert stored_client_ids(server.db_path)[client_id] == 1
    assert sorted(set(statuses)) in ([200, 201], [200, 201, 409], [201, 409])
    assert statuses.count(201) == 1


def _race_one_client_id(url: str, players: list[Player], copies: int) -> tuple[str, list[int]]:
    """``copies`` submits of one client id at once, alternating between two players."""
    client_id = f"race-{uuid.uuid4().hex}"

    async def one(k: int) -> int:
        player = players[k % 2]
        body = {"task_id": player.task_id, "outcome": "none", "client_id": client_id}
        connection = RawConnection(url)
        status, _ = await connection.request("POST", "/api/selections", body, player.headers())
        connection.close()
        return status

    async def race() -> list[int]:
        return list(await asyncio.gather(*(one(k) for k in range(copies))))

    return client_id, asyncio.run(race())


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
