"""kill -9 of the server during submits and during a retrain: nothing lost, nothing doubled."""

from __future__ import annotations

import random
import time
from collections.abc import Callable

import httpx
import pytest

from backend.bench.reliability import (
    LiveServer,
    active_version,
    crash_trials,
    integrity,
    kill_during_retrain,
    make_players,
)


@pytest.mark.slow
def test_kill_9_during_submits_loses_and_duplicates_nothing(
    live_server: Callable[..., LiveServer],
) -> None:
    server = live_server()
    players = make_players(server.url, 8)
    log, audits = crash_trials(server, players, kills=2, rng=random.Random(11))
    print(f"2 kills: {len(log.acknowledged)} acknowledged; audits {audits}")
    assert len(log.acknowledged) >= 10
    for found in audits:
        assert found.integrity == ["ok"]
        assert found.lost == 0 and found.duplicated == 0
        assert found.unacknowledged == 0  # each resubmit after the restart was answered


@pytest.mark.slow
def test_kill_9_during_a_retrain_keeps_the_previous_model_and_the_store(
    live_server: Callable[..., LiveServer],
) -> None:
    server = live_server()
    found = kill_during_retrain(server)
    assert found["integrity"] == ["ok"]
    assert found["active_after"] == found["before"] == found["served_after"]
    # The restarted server still trains and swaps in a new version.
    job = httpx.post(f"{server.url}/api/admin/retrain", headers=server.admin_headers(),
                     timeout=30).json()["job_id"]
    deadline = time.monotonic() + 90
    state = "queued"
    while state in ("queued", "running") and time.monotonic() < deadline:
        time.sleep(0.2)
        state = httpx.get(f"{server.url}/api/admin/retrain/{job}",
                          headers=server.admin_headers(), timeout=30).json()["state"]
    assert state == "done"
    assert active_version(server.db_path) not in (None, found["before"])
    assert integrity(server.db_path) == ["ok"]
