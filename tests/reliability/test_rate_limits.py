"""The per-address submit limit on a real server: real TCP peers, real X-Forwarded-For rules."""

from __future__ import annotations

import uuid
from collections.abc import Callable
from typing import Any

import httpx

from backend.api import errors
from backend.bench.reliability import LiveServer, make_players, open_db, stored_client_ids

CROWDED, ELSEWHERE = "127.0.0.2", "127.0.0.3"  # make_players creates its players from .2


def from_address(server: LiveServer, address: str) -> httpx.Client:
    """An HTTP client whose connections come from ``address``."""
    transport = httpx.HTTPTransport(local_address=address)
    return httpx.Client(base_url=server.url, timeout=30, transport=transport)


def descriptions_stored(server: LiveServer) -> int:
    """Human descriptions in the server's store."""
    with open_db(server.db_path) as connection:
        return int(connection.execute("SELECT count(*) FROM human_descriptions").fetchone()[0])


def test_players_behind_one_address_share_its_limit_and_other_addresses_do_not(
    live_server: Callable[..., LiveServer],
) -> None:
    limit = 8
    server = live_server(submit_rate_per_address_per_minute=limit)
    players = make_players(server.url, 4)
    sent: list[str] = []
    statuses: list[int] = []
    with from_address(server, CROWDED) as crowded:
        for player in players * 3:
            client_id = f"addr-{uuid.uuid4().hex}"
            body = {"task_id": player.task_id, "outcome": "none", "client_id": client_id}
            response = crowded.post("/api/selections", json=body, headers=player.headers())
            sent.append(client_id)
            statuses.append(response.status_code)
        refused = response
        again = {"task_id": players[0].task_id, "outcome": "none", "client_id": sent[0]}
        retry = crowded.post("/api/selections", json=again, headers=players[0].headers())
        described_before = descriptions_stored(server)
        description = _description_body(crowded, players[1].headers())
        spoofed = {**players[1].headers(), "X-Forwarded-For": "198.51.100.7"}  # not a proxy
        refused_description = crowded.post("/api/descriptions", json=description, headers=spoofed)
    assert statuses == [201] * limit + [429] * (len(sent) - limit)
    assert int(refused.headers["Retry-After"]) >= 1
    assert refused.json()["detail"] == errors.ADDRESS_RATE_LIMITED.format(
        seconds=refused.headers["Retry-After"]
    )
    stored = stored_client_ids(server.db_path)
    assert [c for c in sent if stored[c]] == sent[:limit]
    assert (retry.status_code, retry.json()["duplicate"]) == (200, True)  # retries still answered
    assert refused_description.status_code == 429
    assert refused_description.json()["detail"] == errors.ADDRESS_RATE_LIMITED.format(
        seconds=refused_description.headers["Retry-After"]
    )
    assert descriptions_stored(server) == described_before
    with from_address(server, "127.0.0.1") as proxy:  # uvicorn trusts loopback's forwarding
        body = {"task_id": players[2].task_id, "outcome": "none", "client_id": uuid.uuid4().hex}
        forwarded = {**players[2].headers(), "X-Forwarded-For": CROWDED}
        assert proxy.post("/api/selections", json=body, headers=forwarded).status_code == 429
    with from_address(server, ELSEWHERE) as elsewhere:
        body = {"task_id": players[0].task_id, "outcome": "none", "client_id": uuid.uuid4().hex}
        assert elsewhere.post(
            "/api/selections", json=body, headers=players[0].headers()
        ).status_code == 201
        moved = elsewhere.post("/api/descriptions", json=description, headers=players[1].headers())
        assert moved.status_code == 201
    assert descriptions_stored(server) == described_before + 1


def _description_body(client: httpx.Client, headers: dict[str, str]) -> dict[str, Any]:
    task = client.get("/api/describe-tasks/next", headers=headers).json()
    return {
        "environment_id": task["environment_id"],
        "target": task["target"]["id"],
        "symbols": task["lexicon"][:1],
        "client_id": uuid.uuid4().hex,
    }
