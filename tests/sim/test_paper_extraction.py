"""Extraction on the 22 paper environments: every block found, none merged, masks IoU >= 0.9."""

from __future__ import annotations

import numpy as np
import pytest

from sim.observe import observe_scene
from sim.scene import load_scene, paper_scene_paths

PATHS = paper_scene_paths()


def test_all_22_paper_environments_exist() -> None:
    assert len(PATHS) == 22


@pytest.fixture(scope="module")
def observations() -> dict[str, object]:
    """Each paper environment seen by the head camera (built once for the module)."""
    return {path.stem: observe_scene(load_scene(path)) for path in PATHS}


@pytest.mark.parametrize("name", [p.stem for p in PATHS])
def test_every_block_found_none_merged(observations: dict, name: str) -> None:
    observation = observations[name]
    scene_blocks = set(observation.bodies)
    assert observation.missed == []
    assert observation.merged == {}
    assert set(observation.matches) == scene_blocks
    assert len(observation.objects) == len(scene_blocks)  # no split or phantom objects


def test_median_mask_iou_at_least_0_9(observations: dict) -> None:
    ious = [v for o in observations.values() for v in o.iou.values()]
    assert np.median(ious) >= 0.9
    assert min(ious) >= 0.8
