"""kill -9 one of two replicas during submits: after its restart, nothing lost or doubled."""

from __future__ import annotations

import random
import threading
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from backend.bench.reliability import (
    LiveServer,
    SubmitLog,
    make_players,
    resubmit_unacknowledged,
    submit_load,
)

PLAYERS_PER_REPLICA = 8
LOAD_SECONDS = 5.0


def kill_after(server: LiveServer, delay: float) -> threading.Timer:
    """SIGKILL ``server`` after ``delay`` seconds (from a timer thread)."""
    timer = threading.Timer(delay, server.kill9)
    timer.start()
    return timer


def test_kill9_one_replica_during_submits_loses_and_doubles_nothing(
    two_replicas: list[LiveServer], stored_ids: Callable[[], Counter[str]]
) -> None:
    """Load on both; kill -9 replica a; b keeps serving; a restarts; resubmits are idempotent."""
    victim, survivor = two_replicas
    players = make_players(survivor.url, 2 * PLAYERS_PER_REPLICA)
    timer = kill_after(victim, random.Random().uniform(1.0, 3.0))
    shares = ((victim, players[:PLAYERS_PER_REPLICA]), (survivor, players[PLAYERS_PER_REPLICA:]))
    with ThreadPoolExecutor(2) as pool:
        runs = [pool.submit(submit_load, s.url, p, LOAD_SECONDS) for s, p in shares]
        victim_log, survivor_log = (run.result() for run in runs)
    timer.join()
    assert victim.process is not None and victim.process.returncode == -9
    victim.start()  # the same data directory and database, a new port
    resubmits = resubmit_unacknowledged(victim.url, victim_log)
    assert_exactly_once([victim_log, survivor_log], stored_ids())
    print(f"\nkill -9 of one replica: {len(victim_log.acknowledged)} + "
          f"{len(survivor_log.acknowledged)} acknowledged, resubmits {dict(resubmits)}")
    assert victim_log.server_errors == 0 and survivor_log.server_errors == 0
    assert len(survivor_log.acknowledged) > 0 and len(victim_log.acknowledged) > 0
    assert set(resubmits) <= {200, 201}


def assert_exactly_once(logs: list[SubmitLog], counts: Counter[str]) -> None:
    """Every acknowledged client id is one row; nothing is left unacknowledged."""
    acknowledged = set().union(*(log.acknowledged for log in logs))
    assert [c for c in acknowledged if counts[c] == 0] == [], "lost"
    assert [c for c, n in counts.items() if n > 1] == [], "duplicated"
    assert all(not log.unacknowledged for log in logs)
