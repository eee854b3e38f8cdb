"""Fixtures of the live-view tests: a free loopback port and a model fitted on synthetic data."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from backend.identification.model import IdentificationModel
from backend.identification.synthetic import random_dataset


@pytest.fixture
def free_port() -> int:
    """A TCP port that is free on the loopback interface right now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.fixture(scope="session")
def synthetic_model() -> IdentificationModel:
    """SYNTHETIC: a model fitted on simulated annotators' identifications (no human data)."""
    dataset = random_dataset(np.random.default_rng(0), 40)
    return IdentificationModel(l2=1e-3).fit(dataset)


@pytest.fixture(scope="session")
def relational_model(seed_data_dir) -> IdentificationModel:  # type: ignore[no-untyped-def]
    """SYNTHETIC: a model fitted on the seed and relational crowd data (simulated annotators),
    so it has parameters for the relation words."""
    from sim.crowd import plain_and_relational_dataset

    model = IdentificationModel().fit(plain_and_relational_dataset(seed_data_dir))
    assert {"left_of", "on"} <= set(model.lexicon_.relations)
    return model
