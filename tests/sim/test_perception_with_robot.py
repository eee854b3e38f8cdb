"""Extraction with the PR2 at the table, through its own head camera: no robot part is an object."""

from __future__ import annotations

import pytest

from sim.observe import observe
from sim.robot import pr2
from sim.scene import PAPER_SCENES_DIR, load_scene
from sim.world import build_scene


@pytest.mark.parametrize("name", ["e3_2", "e5_2"])
def test_every_block_found_and_nothing_else(pb_client: int, name: str) -> None:
    scene = load_scene(PAPER_SCENES_DIR / f"{name}.json")
    bodies = build_scene(pb_client, scene)
    robot = pr2.load_pr2(pb_client)
    observation = observe(pb_client, scene, bodies, robot.head_camera())
    robot_pixels = observation.frame.segmentation == robot.body
    assert robot_pixels.any()  # the camera does see parts of the robot
    assert observation.missed == []
    assert observation.merged == {}
    assert len(observation.objects) == len(scene.blocks)
    assert min(observation.iou.values()) >= 0.85
    for obj in observation.objects:
        assert (obj.mask & robot_pixels).sum() < 0.05 * obj.mask.sum()
