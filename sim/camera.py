"""The PR2's head camera: a pinhole RGB-D sensor rendered with pybullet's CPU renderer.

Camera frame convention (OpenCV): x to the right in the image, y down, z along the optical axis.
Pixel (u, v) is column u, row v; its centre is at (u + 0.5, v + 0.5) in image coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.world import p


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera: image size, vertical field of view, clip planes; pose (eye, target, up)."""

    width: int = 640
    height: int = 480
    fov_y_deg: float = 58.0
    near: float = 0.1
    far: float = 3.5
    eye: tuple[float, float, float] = (0.0, -0.62, 0.72)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)

    @property
    def focal_px(self) -> float:
        """Focal length in pixels (square pixels: the same along x and y)."""
        return (self.height / 2) / math.tan(math.radians(self.fov_y_deg) / 2)

    def intrinsics(self) -> np.ndarray:
        """The 3x3 pinhole matrix K: camera-frame points to image coordinates (centres at +0.5)."""
        f = self.focal_px
        return np.array([[f, 0.0, self.width / 2], [0.0, f, self.height / 2], [0.0, 0.0, 1.0]])

    def rotation(self) -> np.ndarray:
        """Columns: the camera's x (right), y (down), z (forward) axes in the world frame."""
        eye, target, up = (
            np.asarray(v, dtype=np.float64) for v in (self.eye, self.target, self.up)
        )
        forward = target - eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, up)
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        return np.column_stack([right, down, forward])

    def camera_to_world(self) -> np.ndarray:
        """The 4x4 homogeneous transform from the camera frame to the world frame."""
        transform = np.eye(4)
        transform[:3, :3] = self.rotation()
        transform[:3, 3] = self.eye
        return transform

    def view_matrix(self) -> list[float]:
        """pybullet's (OpenGL, column-major) view matrix."""
        return list(p.computeViewMatrix(self.eye, self.target, self.up))

    def projection_matrix(self) -> list[float]:
        """pybullet's (OpenGL, column-major) projection matrix."""
        return list(
            p.computeProjectionMatrixFOV(
                self.fov_y_deg, self.width / self.height, self.near, self.far
            )
        )


#: The PR2's head camera (a Kinect-like RGB-D sensor, ~58 deg vertical field of view) with the robot
#: at the near table edge: 0.62 m behind the table centre (-y), 0.72 m above the table top
#: (1.46 m above the floor), looking down at the table centre.
HEAD_CAMERA = CameraSpec()


@dataclass
class Frame:
    """One rendered camera frame: RGB, metric depth and the renderer's ground-truth segmentation."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: (
        np.ndarray
    )  # (H, W) float32, metres along the optical axis; camera.far where nothing was hit
    segmentation: (
        np.ndarray
    )  # (H, W) int32 body ids, -1 for background (ground truth: scoring only)
    camera: CameraSpec

    def intrinsics(self) -> np.ndarray:
        """The camera's 3x3 pinhole matrix K."""
        return self.camera.intrinsics()

    def camera_to_world(self) -> np.ndarray:
        """The 4x4 transform from the camera frame to the world frame."""
        return self.camera.camera_to_world()

    def valid_depth(self) -> np.ndarray:
        """Pixels where the renderer hit a surface before the far plane, (H, W) bool."""
        return self.depth < self.camera.far * 0.999

    def pixels_to_camera(self, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
        """Back-project pixels (columns ``us``, rows ``vs``) to camera-frame points, (N, 3)."""
        us, vs = np.asarray(us), np.asarray(vs)
        z = self.depth[vs, us].astype(np.float64)
        f = self.camera.focal_px
        x = (us + 0.5 - self.camera.width / 2) / f * z
        y = (vs + 0.5 - self.camera.height / 2) / f * z
        return np.column_stack([x, y, z])

    def pixels_to_world(self, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
        """Back-project pixels (columns ``us``, rows ``vs``) to world-frame points, shape (N, 3)."""
        transform = self.camera_to_world()
        return self.pixels_to_camera(us, vs) @ transform[:3, :3].T + transform[:3, 3]

    def point_cloud(self) -> np.ndarray:
        """World-frame points of every valid pixel, shape (N, 3), in row-major pixel order."""
        vs, us = np.nonzero(self.valid_depth())
        return self.pixels_to_world(us, vs)


def world_to_pixels(camera: CameraSpec, points: np.ndarray) -> np.ndarray:
    """Project world-frame points to image coordinates (u, v), (N, 2); pixel centres at +0.5."""
    transform = camera.camera_to_world()
    cam = (np.asarray(points, dtype=np.float64) - transform[:3, 3]) @ transform[:3, :3]
    return cam[:, :2] / cam[:, 2:3] * camera.focal_px + np.array(
        [camera.width / 2, camera.height / 2]
    )


def linearise_depth(zbuffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """Metric depth along the optical axis from OpenGL's non-linear z-buffer values in [0, 1]."""
    zbuffer = np.asarray(zbuffer, dtype=np.float64)
    return (far * near / (far - (far - near) * zbuffer)).astype(np.float32)


def render(client: int, camera: CameraSpec = HEAD_CAMERA) -> Frame:
    """Render RGB, depth and segmentation with pybullet's CPU renderer (ER_TINY_RENDERER)."""
    _, _, rgba, zbuffer, segmentation = p.getCameraImage(
        camera.width,
        camera.height,
        viewMatrix=camera.view_matrix(),
        projectionMatrix=camera.projection_matrix(),
        renderer=p.ER_TINY_RENDERER,
        shadow=0,
        lightDirection=(0.4, -0.6, 1.0),
        lightAmbientCoeff=0.55,
        lightDiffuseCoeff=0.45,
        lightSpecularCoeff=0.05,
        physicsClientId=client,
    )
    shape = (camera.height, camera.width)
    rgb = np.ascontiguousarray(np.reshape(np.asarray(rgba, dtype=np.uint8), (*shape, 4))[:, :, :3])
    depth = linearise_depth(np.reshape(zbuffer, shape), camera.near, camera.far)
    # Without ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX pybullet gives body ids, -1 for none.
    seg = np.reshape(np.asarray(segmentation, dtype=np.int32), shape)
    return Frame(rgb=rgb, depth=depth, segmentation=seg, camera=camera)
