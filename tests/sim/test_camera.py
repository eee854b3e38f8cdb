"""The head camera: rendered shapes and ranges, metric depth and consistent projections."""

from __future__ import annotations

import numpy as np
import pytest

from sim.camera import HEAD_CAMERA, linearise_depth, render, world_to_pixels
from sim.scene import parse_scene
from sim.world import TABLE, build_scene

SCENE = parse_scene(
    {
        "blocks": [
            {"id": "a", "color": "green", "size": [0.06, 0.06, 0.06], "position": [0.0, 0.0]},
            {"id": "b", "color": "blue", "size": [0.04, 0.04, 0.12], "position": [-0.25, 0.15]},
        ]
    }
)


def test_head_camera_sits_behind_the_near_edge_looking_at_the_table() -> None:
    eye = np.array(HEAD_CAMERA.eye)
    assert eye[1] < -TABLE.size_y / 2
    assert 1.4 <= eye[2] + TABLE.height <= 1.5
    forward = HEAD_CAMERA.rotation()[:, 2]
    to_centre = -eye / np.linalg.norm(eye)
    assert forward @ to_centre == pytest.approx(1.0)
    # Pixels left of the centre column are at smaller world x: +x is to the right in the image.
    right = HEAD_CAMERA.rotation()[:, 0]
    assert right @ np.array([1.0, 0.0, 0.0]) > 0.99


def test_render_shapes_types_and_ranges(pb_client: int) -> None:
    bodies = build_scene(pb_client, SCENE)
    frame = render(pb_client)
    h, w = HEAD_CAMERA.height, HEAD_CAMERA.width
    assert frame.rgb.shape == (h, w, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (h, w) and frame.depth.dtype == np.float32
    assert frame.segmentation.shape == (h, w) and frame.segmentation.dtype == np.int32
    assert HEAD_CAMERA.near <= frame.depth.min() and frame.depth.max() <= HEAD_CAMERA.far + 1e-4
    assert set(bodies.values()) <= set(np.unique(frame.segmentation).tolist())
    green = frame.rgb[frame.segmentation == bodies["a"]].mean(axis=0)
    assert green[1] > green[0] + 30 and green[1] > green[2] + 30


def test_depth_back_projects_onto_the_geometry(pb_client: int) -> None:
    bodies = build_scene(pb_client, SCENE)
    frame = render(pb_client)
    table = int(np.bincount(frame.segmentation[frame.segmentation >= 0]).argmax())
    assert table not in bodies.values()
    vs, us = np.nonzero(frame.segmentation == table)
    points = frame.pixels_to_world(us, vs)
    # The table body's top face: not the slab's front edge nor the legs (same body).
    top = (points[:, 1] > -TABLE.size_y / 2 + 0.01) & (points[:, 2] > -0.05)
    assert top.sum() > 0.9 * (points[:, 2] > -0.05).sum()
    assert np.abs(points[top, 2]).max() < 2e-3
    vs, us = np.nonzero(frame.segmentation == bodies["a"])
    cube = frame.pixels_to_world(us, vs)
    assert cube[:, 2].max() == pytest.approx(0.06, abs=2e-3)
    assert np.abs(cube[:, :2]).max() < 0.03 + 3e-3


def test_projection_inverts_back_projection(pb_client: int) -> None:
    build_scene(pb_client, SCENE)
    frame = render(pb_client)
    rng = np.random.default_rng(0)
    us = rng.integers(0, HEAD_CAMERA.width, 200)
    vs = rng.integers(0, HEAD_CAMERA.height, 200)
    keep = frame.valid_depth()[vs, us]
    uv = world_to_pixels(HEAD_CAMERA, frame.pixels_to_world(us[keep], vs[keep]))
    assert uv == pytest.approx(np.column_stack([us[keep], vs[keep]]) + 0.5, abs=1e-6)
    assert frame.intrinsics()[0, 0] == pytest.approx(HEAD_CAMERA.focal_px)


def test_linearise_depth_end_points() -> None:
    depth = linearise_depth(np.array([0.0, 1.0]), near=0.1, far=3.0)
    assert depth == pytest.approx([0.1, 3.0])
