"""The converted PR2: cached URDF, loadable by pybullet and yourdfpy, same kinematics as rai."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest
import yourdfpy

from sim.robot import pr2


@pytest.fixture(scope="module")
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


def test_urdf_is_cached_under_the_robotic_version(tmp_path):
    first = pr2.urdf_path(tmp_path)
    stamp = first.stat().st_mtime_ns
    again = pr2.urdf_path(tmp_path)
    assert again == first and again.stat().st_mtime_ns == stamp
    assert first.parent.name == pr2.cache_key() and pr2.robotic_version() in first.parent.name
    assert not [d for d in tmp_path.iterdir() if d.name.startswith(".build-")]


def test_pybullet_loads_fewer_than_128_links_with_fixed_gripper_extras(client):
    robot = pr2.load_pr2(client)
    assert p.getNumJoints(robot.body, physicsClientId=client) < 128
    kinds = {
        p.getJointInfo(robot.body, j, physicsClientId=client)[1].decode(): p.getJointInfo(
            robot.body, j, physicsClientId=client
        )[2]
        for j in range(p.getNumJoints(robot.body, physicsClientId=client))
    }
    movable = {n for n, k in kinds.items() if k != p.JOINT_FIXED}
    assert "r_gripper_joint" not in movable and "r_gripper_l_parallel_root_joint" not in movable
    assert set(pr2.arm_joints("right")) <= movable and set(pr2.finger_joints("left")) <= movable
    # mirrored finger: its limits are the leader's, sign-flipped
    mirrored = robot.joint_index("r_gripper_r_finger_joint")
    info = p.getJointInfo(robot.body, mirrored, physicsClientId=client)
    assert info[8] == pytest.approx(-0.548) and info[9] == pytest.approx(0.0)


def test_yourdfpy_loads_the_urdf_with_meshes():
    model = yourdfpy.URDF.load(str(pr2.urdf_path()), build_scene_graph=True, load_meshes=True)
    assert model.validate()
    assert "r_wrist_roll_joint" in model.actuated_joint_names
    assert len(model.scene.geometry) > 20


def _random_configuration(rng: np.random.Generator, config) -> np.ndarray:
    q = config.getJointState()
    limits = config.getJointLimits()
    for i in range(3, len(q)):  # keep the base joint where the robot stands
        lo, hi = (limits[0, i], limits[1, i]) if limits[0, i] < limits[1, i] else (-3.0, 3.0)
        q[i] = rng.uniform(lo, hi)
    return q


def test_gripper_forward_kinematics_agree_with_rai(client):
    robot = pr2.load_pr2(client)
    config = pr2.rai_config()
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(20):
        config.setJointState(_random_configuration(rng, config))
        values = pr2.rai_joint_values(config)
        robot.reset_joints({n: v for n, v in values.items() if n in robot.joints})
        for side in pr2.SIDES:
            frame = config.getFrame(pr2.rai_gripper_frame(side))
            position, rotation = robot.tool_pose(side)
            worst = max(worst, float(np.linalg.norm(position - frame.getPosition())))
            # rai's gripper z axis points back along the palm x axis (the approach)
            assert np.allclose(frame.getRotationMatrix()[:, 2], -rotation[:, 0], atol=1e-5)
    assert worst < 1e-5
