"""KOMO grasp motion: the returned path satisfies the constraints it was planned under."""

from __future__ import annotations

import numpy as np
import pytest

from sim.robot import motion, pr2


def _rai_at(plan: motion.GraspPlan, row: int):
    config = pr2.rai_config()
    config.selectJoints(plan.joint_names)
    config.setJointState(plan.path[row])
    return config


def test_plan_reaches_the_grasp_pose_aligned_and_lifts(box_cloud):
    target = box_cloud((0.15, 0.05), (0.04, 0.04, 0.04), 20.0)
    neighbour = box_cloud((0.15, 0.17), (0.04, 0.04, 0.04), 0.0)
    plan = motion.plan_grasp(target, [neighbour])
    assert plan.side == "right"  # the target is on the robot's right
    assert plan.eq <= motion.MAX_EQ and plan.ineq <= motion.MAX_INEQ
    gripper = pr2.rai_gripper_frame(plan.side)
    grasp = plan.candidate
    at_grasp = _rai_at(plan, plan.grasp_slice).getFrame(gripper)
    assert np.linalg.norm(at_grasp.getPosition() - grasp.position) < 0.005
    rotation = at_grasp.getRotationMatrix()
    assert rotation[:, 2] @ -grasp.approach > 0.999  # approach direction
    assert abs(rotation[:, 0] @ grasp.closing) > 0.999  # fingers close along d
    lifted = _rai_at(plan, len(plan.path) - 1).getFrame(gripper).getPosition()
    assert lifted - grasp.position == pytest.approx([0, 0, motion.LIFT_HEIGHT], abs=0.005)


def test_plan_respects_joint_limits_and_keeps_the_arm_off_the_table(box_cloud):
    plan = motion.plan_grasp(box_cloud((-0.2, 0.15), (0.03, 0.03, 0.10), 0.0))
    assert plan.side == "left"
    config = pr2.rai_config()
    config.selectJoints(plan.joint_names)
    limits = config.getJointLimits()
    bounded = limits[0] < limits[1]
    assert np.all(plan.path[:, bounded] >= limits[0, bounded] - 1e-3)
    assert np.all(plan.path[:, bounded] <= limits[1, bounded] + 1e-3)
    motion._add_box(config, "table", (0.0, 0.0, -0.02), motion.TABLE_SIZE, 0.0, 1)
    for q in plan.path:
        config.setJointState(q)
        hits = [c for c in config.getCollisions(0.0) if "table" in c[:2] and c[2] < -0.002]
        assert not hits


def test_an_unreachable_object_raises_planning_error(box_cloud):
    far = box_cloud((0.0, 1.5), (0.04, 0.04, 0.04), 0.0)
    with pytest.raises(motion.PlanningError, match="no feasible grasp motion"):
        motion.plan_grasp(far, sides=["right"])


@pytest.mark.parametrize("corner", [(-1, -1), (-1, 1), (1, -1), (1, 1)])
def test_the_workspace_corners_are_reachable(corner, box_cloud):
    from sim.scene import WORKSPACE

    x = corner[0] * (WORKSPACE.half_x - 0.025)
    y = corner[1] * (WORKSPACE.half_y - 0.025)
    plan = motion.plan_grasp(box_cloud((x, y), (0.04, 0.04, 0.04), 0.0))
    assert plan.eq <= motion.MAX_EQ and plan.ineq <= motion.MAX_INEQ


def test_the_waypoint_check_screens_candidates_before_their_path_solve(box_cloud):
    from sim.robot.grasp import grasp_candidates, object_shape

    near = box_cloud((0.1, 0.0), (0.04, 0.04, 0.04), 0.0)
    far = box_cloud((0.0, 1.5), (0.04, 0.04, 0.04), 0.0)
    world = motion.ArmWorld("right", object_shape(near), [])
    passed = motion.check_waypoints(world, grasp_candidates(near, motion.shoulder("right"))[0])
    assert passed.passes() and passed.q.shape == (3, 7)
    far_world = motion.ArmWorld("right", object_shape(far), [])
    failed = motion.check_waypoints(far_world, grasp_candidates(far, motion.shoulder("right"))[0])
    assert not failed.passes() and failed.eq > 10 * motion.WAYPOINT_MAX_EQ
    plan = motion.plan_grasp(near)
    stages = [a.stage for a in plan.attempts]
    assert stages[0] == "waypoints" and stages[-1] == "path"
    checked = [a for a in plan.attempts if a.stage == "waypoints"]
    assert checked[-1].accepted  # the accepted path's candidate passed its check first
    assert plan.summary()["checks"] == len(checked)
