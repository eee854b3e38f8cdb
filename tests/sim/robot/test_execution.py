"""Physics execution: the PR2 lifts and holds a block by friction alone, and misses are misses."""

from __future__ import annotations

import pybullet as p
import pytest

from sim import world
from sim.robot import execution, motion, pr2
from sim.scene import parse_scene

BLOCK = {"id": "a", "color": "red", "size": [0.10, 0.04, 0.04], "position": [0.2, 0.1], "yaw": 30}


@pytest.fixture
def single_block_world():
    client = world.connect()
    bodies = world.build_scene(client, parse_scene({"blocks": [BLOCK]}))
    robot = pr2.load_pr2(client)
    yield robot, bodies["a"]
    p.disconnect(client)


def test_grasp_lift_and_hold_one_block(single_block_world, box_cloud):
    robot, block = single_block_world
    plan = motion.plan_grasp(box_cloud(BLOCK["position"], BLOCK["size"], BLOCK["yaw"]))
    frames = []
    executor = execution.Executor(robot, on_frame=frames.append)
    result = executor.execute(plan, [block])
    assert result.grasped_body == block
    assert result.min_hold_lift[block] > execution.MIN_LIFT
    assert result.lift[block] == pytest.approx(motion.LIFT_HEIGHT, abs=0.02)
    assert p.getNumConstraints(physicsClientId=robot.client) == 2  # the finger gears only
    assert result.sim_s >= execution.HOLD_S + execution.LIFT_S
    assert len(frames) > 100 and frames == sorted(frames)


def test_closing_beside_the_block_grasps_nothing(single_block_world, box_cloud):
    robot, block = single_block_world
    # plan for a (phantom) block 15 cm to the left of the real one
    phantom = box_cloud((0.05, 0.1), BLOCK["size"], BLOCK["yaw"])
    plan = motion.plan_grasp(phantom)
    result = execution.Executor(robot).execute(plan, [block])
    assert result.grasped_body is None
    assert result.lift[block] < 0.01
