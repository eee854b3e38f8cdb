"""The PR2 in the live view: its URDF meshes in viser (``ViserUrdf``), posed from joint angles."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import viser
import viser.transforms as vtf
from viser.extras import ViserUrdf


class RobotModel:
    """A URDF robot in a viser scene whose joint frames follow the angles it is given.

    ``ViserUrdf.update_cfg`` recomputes and compares the frame of every joint: 236 for the
    converted PR2, of which 210 are fixed, about 75 ms per call on the shared 2-core machine, more
    than a 30 Hz frame. Only the frames of movable joints ever change, so :meth:`update` sends
    just those (the fixed ones were posed once, at construction).
    """

    def __init__(self, server: viser.ViserServer, urdf_path: Path, root: str = "/robot") -> None:
        self.urdf = ViserUrdf(server, urdf_path, root_node_name=root)
        self.joint_names: tuple[str, ...] = self.urdf.get_actuated_joint_names()
        pairs = zip(self.urdf._joint_map_values, self.urdf._joint_frames, strict=True)
        self._movable: list[tuple[Any, Any]] = [(j, f) for j, f in pairs if j.type != "fixed"]
        self.urdf.update_cfg(np.zeros(len(self.joint_names)))

    def update(self, angles: np.ndarray) -> None:
        """Pose the robot: ``angles`` of :attr:`joint_names`, in that order."""
        q = np.asarray(angles, dtype=np.float64)
        if q.shape != (len(self.joint_names),):
            raise ValueError(f"expected {len(self.joint_names)} joint angles, got shape {q.shape}")
        model = self.urdf._urdf
        model.update_cfg(q)
        for joint, frame in self._movable:
            transform = model.get_transform(joint.child, joint.parent)
            frame.wxyz = vtf.SO3.from_matrix(transform[:3, :3]).wxyz
            frame.position = transform[:3, 3]
