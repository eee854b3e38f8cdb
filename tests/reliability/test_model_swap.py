"""Retraining again and again while 32 clients call /identify: no failure, no unknown version."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from backend.bench.reliability import LiveServer, anachronisms, swap_under_load, version_times


@pytest.mark.slow
def test_identify_never_fails_while_models_are_swapped(
    live_server: Callable[..., LiveServer],
) -> None:
    server = live_server(identify_cache_size=0)
    log = swap_under_load(server, clients=32, seconds=4.0, min_retrains=2)
    created = version_times(server)
    print(f"swap: {log.ok} answers, {log.retrains} retrains, versions {dict(log.versions)}")
    assert sum(log.failed.values()) == 0, log.failed
    assert log.ok >= 100
    assert log.retrains >= 2 and len(log.versions) >= 2
    assert anachronisms(log, created) == 0
