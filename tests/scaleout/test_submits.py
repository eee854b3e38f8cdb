"""Two replicas on one PostgreSQL database: concurrent submits are stored exactly once."""

from __future__ import annotations

import threading
import uuid
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import httpx

from backend.bench.reliability import LiveServer, Player, SubmitLog, make_players, submit_load

PLAYERS_PER_REPLICA = 8
LOAD_SECONDS = 6.0
DUPLICATES = 20


def load_both(servers: list[LiveServer], players: list[list[Player]], seconds: float
              ) -> list[SubmitLog]:
    """Each server gets its own players' submit loop, all at the same time; their logs."""
    with ThreadPoolExecutor(len(servers)) as pool:
        pairs = zip(servers, players, strict=True)
        runs = [pool.submit(submit_load, s.url, p, seconds) for s, p in pairs]
        return [run.result() for run in runs]


def test_concurrent_submits_to_two_replicas_are_stored_exactly_once(
    two_replicas: list[LiveServer], stored_ids: Callable[[], Counter[str]]
) -> None:
    """Players on both replicas at once: no 5xx; every acknowledged submit is one row."""
    servers = two_replicas
    players = make_players(servers[0].url, 2 * PLAYERS_PER_REPLICA)
    rows_before = sum(stored_ids().values())
    logs = load_both(servers, [players[:PLAYERS_PER_REPLICA], players[PLAYERS_PER_REPLICA:]],
                     LOAD_SECONDS)
    counts = stored_ids()
    acknowledged = set().union(*(log.acknowledged for log in logs))
    print(f"\ntwo replicas: {len(acknowledged)} acknowledged submits in {LOAD_SECONDS:.0f} s "
          f"({sum(log.rate() for log in logs):.0f}/s, p99 "
          f"{max(log.p99_ms() for log in logs):.0f} ms)")
    assert all(log.server_errors == 0 for log in logs), [log.statuses for log in logs]
    assert all(len(log.acknowledged) > 0 for log in logs)
    assert [c for c in acknowledged if counts[c] != 1] == []
    # Nothing was refused or unanswered, so the store holds the acknowledged rows and no others.
    assert all(not log.unacknowledged for log in logs)
    assert sum(counts.values()) - rows_before == len(acknowledged)


def send_to_both(servers: list[LiveServer], player: Player, body: dict[str, object]
                 ) -> list[int]:
    """POST the same submit to every server at the same moment; the statuses."""
    barrier = threading.Barrier(len(servers))

    def send(server: LiveServer) -> int:
        with httpx.Client(base_url=server.url, timeout=30) as client:
            client.get("/health")  # connect first, so that the barrier lines up the POSTs
            barrier.wait()
            return client.post("/api/selections", json=body, headers=player.headers()).status_code

    with ThreadPoolExecutor(len(servers)) as pool:
        return list(pool.map(send, servers))


def test_duplicate_client_ids_sent_to_both_replicas_are_stored_once(
    two_replicas: list[LiveServer], stored_ids: Callable[[], Counter[str]]
) -> None:
    """The same client id at both replicas at once: one row; one 201, the other the stored row."""
    servers = two_replicas
    player = make_players(servers[1].url, 1)[0]
    statuses: list[list[int]] = []
    client_ids = [uuid.uuid4().hex for _ in range(DUPLICATES)]
    for client_id in client_ids:
        body = {"task_id": player.task_id, "outcome": "selected", "selected": player.objects[:1],
                "client_id": client_id}
        statuses.append(sorted(send_to_both(servers, player, body)))
    counts = stored_ids()
    assert [counts[c] for c in client_ids] == [1] * DUPLICATES
    assert statuses == [[200, 201]] * DUPLICATES
