"""Fixtures of the simulation tests: a pybullet DIRECT client, disconnected after each test."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from sim.world import connect, p


@pytest.fixture
def pb_client() -> Iterator[int]:
    """A fresh headless pybullet client (gravity set); disconnected when the test ends."""
    client = connect()
    yield client
    p.disconnect(physicsClientId=client)
