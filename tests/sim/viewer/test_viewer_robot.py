"""The PR2's view model: the fast update poses every frame exactly like ViserUrdf's full one."""

from __future__ import annotations

import numpy as np
import pytest
import viser

from sim.robot import pr2
from sim.viewer_robot import RobotModel


def _frame_poses(model: RobotModel) -> np.ndarray:
    frames = model.urdf._joint_frames
    return np.array([[*f.position, *f.wxyz] for f in frames])


def test_update_matches_the_full_viser_urdf_update(free_port: int) -> None:
    server = viser.ViserServer(host="127.0.0.1", port=free_port, verbose=False)
    try:
        model = RobotModel(server, pr2.urdf_path())
        limits = model.urdf.get_actuated_joint_limits()
        low = np.array([lo if lo is not None else -np.pi for lo, _ in limits.values()])
        high = np.array([hi if hi is not None else np.pi for _, hi in limits.values()])
        rng = np.random.default_rng(11)
        for _ in range(3):
            q = rng.uniform(low, high)
            model.update(q)
            fast = _frame_poses(model)
            model.urdf.update_cfg(q)
            full = _frame_poses(model)
            np.testing.assert_allclose(fast[:, :3], full[:, :3], atol=1e-9)
            # q and -q are the same rotation
            dots = np.abs(np.sum(fast[:, 3:] * full[:, 3:], axis=1))
            np.testing.assert_allclose(dots, 1.0, atol=1e-9)
        with pytest.raises(ValueError, match="joint angles"):
            model.update(np.zeros(3))
    finally:
        server.stop()
