"""Random scenes: reproducible, valid, blocks at least 1 cm apart, the three shapes."""

from __future__ import annotations

import numpy as np
import pytest

from sim.generate import GenerationError, min_gap, polygon_gap, random_scene
from sim.scene import WORKSPACE, parse_scene


def test_same_seed_same_scene_and_different_seeds_differ() -> None:
    first = random_scene(np.random.default_rng(7), 6)
    assert first == random_scene(np.random.default_rng(7), 6)
    assert first != random_scene(np.random.default_rng(8), 6)


@pytest.mark.parametrize("seed", range(20))
def test_random_scenes_are_valid_and_apart(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 11))
    scene = random_scene(rng, n)
    assert len(scene.blocks) == n
    assert parse_scene(scene.to_dict()) == scene
    assert min_gap(scene) >= 0.01 - 1e-9
    for block in scene.blocks:
        corners = block.footprint()
        assert np.abs(corners[:, 0]).max() <= WORKSPACE.half_x
        assert np.abs(corners[:, 1]).max() <= WORKSPACE.half_y
        assert sorted(block.size)[:2][0] <= 0.06  # graspable across its narrow side


def test_polygon_gap() -> None:
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    assert polygon_gap(square, square + np.array([3.0, 0.0])) == pytest.approx(2.0)
    assert polygon_gap(square, square + np.array([2.0, 2.0])) == pytest.approx(np.sqrt(2.0))


def test_impossible_request_is_reported() -> None:
    with pytest.raises(GenerationError, match="could not place"):
        random_scene(np.random.default_rng(0), 26, gap=0.2)


def test_rounding_positions_never_pushes_a_block_out_of_the_workspace() -> None:
    # Seed 45 once placed a block whose rounded centre put a corner 0.2 mm past the edge.
    for seed in range(100):
        n = int(np.random.default_rng(seed).integers(3, 11))
        scene = random_scene(np.random.default_rng(seed), n)
        corners = np.vstack([b.footprint() for b in scene.blocks])
        assert np.abs(corners[:, 0]).max() <= WORKSPACE.half_x
        assert np.abs(corners[:, 1]).max() <= WORKSPACE.half_y
