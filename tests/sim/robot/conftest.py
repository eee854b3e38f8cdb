"""Fixtures of the robot tests: point clouds of boxes as the head camera would see them."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest


def make_box_cloud(
    centre_xy: tuple[float, float],
    size: tuple[float, float, float],
    yaw_deg: float,
    n: int = 600,
    seed: int = 0,
) -> np.ndarray:
    """Points on the top, front (-y) and two side faces of a box resting on the table, (n, 3)."""
    rng = np.random.default_rng(seed)
    extent = np.asarray(size, dtype=np.float64)
    pts = rng.uniform(-0.5, 0.5, (n, 3)) * extent
    face = rng.integers(0, 3, n)
    pts[face == 0, 2] = extent[2] / 2
    pts[face == 1, 1] = -extent[1] / 2
    sides = face == 2
    pts[sides, 0] = np.where(rng.random(sides.sum()) < 0.5, -extent[0] / 2, extent[0] / 2)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return pts @ rotation.T + np.array([centre_xy[0], centre_xy[1], extent[2] / 2])


@pytest.fixture
def box_cloud() -> Callable[..., np.ndarray]:
    """``box_cloud(centre_xy, size, yaw_deg)``: a synthetic extracted point cloud of a box."""
    return make_box_cloud


@pytest.fixture(scope="session")
def relational_model(seed_data_dir):
    """SYNTHETIC: a model fitted on the seed and relational crowd data (simulated annotators),
    so it has parameters for the relation words."""
    from backend.identification.model import IdentificationModel
    from sim.crowd import plain_and_relational_dataset

    model = IdentificationModel().fit(plain_and_relational_dataset(seed_data_dir))
    assert {"left_of", "on"} <= set(model.lexicon_.relations)
    return model
