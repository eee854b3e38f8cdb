"""The grasp heuristic: thinnest horizontal direction, grasp point, candidates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.robot.grasp import (
    MAX_GRASP_WIDTH,
    PAD_HALF_HEIGHT,
    PAD_REACH,
    SUPPORT_CLEARANCE,
    TABLE_CLEARANCE,
    GraspError,
    floor_height,
    grasp_candidates,
    grasp_height,
    object_shape,
    objects_on,
    thinnest_direction,
)


def _angle_between_axes(d: np.ndarray, yaw_deg: float) -> float:
    """Angle [deg] between the line along d and the line at yaw_deg (mod 180)."""
    diff = (math.degrees(math.atan2(d[1], d[0])) - yaw_deg) % 180.0
    return min(diff, 180.0 - diff)


@pytest.mark.parametrize("yaw", [0.0, 17.0, 45.0, 73.0, 120.0, 160.0])
def test_thinnest_direction_is_the_short_side_of_a_bar(yaw, box_cloud):
    points = box_cloud((0.1, 0.05), (0.10, 0.04, 0.04), yaw)
    d, thickness = thinnest_direction(points)
    # the bar's short side is its local y axis: yaw + 90 degrees
    assert _angle_between_axes(d, yaw + 90.0) < 1.0
    assert d[2] == 0.0 and np.linalg.norm(d) == pytest.approx(1.0)
    assert thickness == pytest.approx(0.04, abs=0.002)


def test_thickness_of_a_cube_is_its_side_not_its_diagonal(box_cloud):
    d, thickness = thinnest_direction(box_cloud((0.0, 0.0), (0.05, 0.05, 0.05), 30.0))
    assert thickness == pytest.approx(0.05, abs=0.002)
    assert min(_angle_between_axes(d, 30.0), _angle_between_axes(d, 120.0)) < 1.0


def test_shape_reads_extents_and_height(box_cloud):
    shape = object_shape(box_cloud((-0.2, 0.1), (0.03, 0.03, 0.10), 10.0))
    assert shape.is_tall
    assert shape.top == pytest.approx(0.10, abs=1e-9)
    centre, size, _ = shape.box()
    assert np.allclose(centre[:2], (-0.2, 0.1), atol=0.003)
    assert np.allclose(size, (0.03, 0.03, 0.10), atol=0.003)


def test_grasp_position_is_the_centre_at_the_mean_height_clear_of_the_table(box_cloud):
    points = box_cloud((0.1, 0.0), (0.03, 0.03, 0.03), 0.0)
    candidates = grasp_candidates(points, np.array([0.2, -0.5, 0.3]))
    best = candidates[0]
    # the cloud is the top and front faces: its mean is off towards the camera, its extent is not
    assert points.mean(axis=0)[1] < -0.003
    assert np.allclose(best.position[:2], (0.1, 0.0), atol=0.001)
    shape = object_shape(points)
    # a 3 cm cube's mean is too low for pads tilted 60 degrees: the grasp is raised
    assert best.position[2] == pytest.approx(grasp_height(shape, best.pitch_deg))
    assert best.position[2] > points.mean(axis=0)[2]
    assert best.position[2] < shape.top


def test_candidates_close_along_d_and_approach_from_the_arm(box_cloud):
    points = box_cloud((0.2, 0.1), (0.10, 0.04, 0.04), 0.0)
    shoulder = np.array([0.19, -0.55, 0.3])
    for c in grasp_candidates(points, shoulder):
        assert abs(c.closing @ c.approach_xy) < 1e-9
        assert c.approach_xy[:2] @ (np.array([0.2, 0.1]) - shoulder[:2]) > 0
        assert c.approach[2] < 0 or c.pitch_deg == 0
    assert _angle_between_axes(grasp_candidates(points, shoulder)[0].closing, 90.0) < 1.0


def test_tall_blocks_are_approached_nearly_horizontally_unless_near(box_cloud):
    shoulder = np.array([0.19, -0.55, 0.3])
    tall = grasp_candidates(box_cloud((0.1, 0.1), (0.03, 0.03, 0.11), 0), shoulder)
    cube = grasp_candidates(box_cloud((0.1, 0.1), (0.04, 0.04, 0.04), 0), shoulder)
    assert tall[0].pitch_deg <= 15 and cube[0].pitch_deg >= 45
    near = grasp_candidates(box_cloud((0.1, -0.22), (0.03, 0.03, 0.11), 0), shoulder)
    assert near[0].pitch_deg == 90


def test_objects_too_thick_for_the_gripper_and_bad_clouds_are_refused(box_cloud):
    wide = box_cloud((0, 0), (0.09, 0.09, 0.05), 0)
    assert object_shape(wide).width > MAX_GRASP_WIDTH
    with pytest.raises(GraspError, match="thick"):
        grasp_candidates(wide, np.zeros(3))
    with pytest.raises(GraspError):
        thinnest_direction(np.zeros((0, 3)))
    with pytest.raises(GraspError):
        thinnest_direction(np.full((4, 3), np.nan))


def test_no_point_reaches_deeper_into_the_gripper_than_the_free_depth(box_cloud):
    from sim.robot.grasp import FREE_DEPTH

    points = box_cloud((0.0, 0.1), (0.10, 0.04, 0.04), 90.0)  # a bar along the approach
    for c in grasp_candidates(points, np.array([0.0, -0.55, 0.3])):
        depth = np.max((c.position - points) @ c.approach)
        assert depth <= FREE_DEPTH + 1e-6 or c.position[2] == pytest.approx(0.04 - 0.008)


def _raised(cloud: np.ndarray, dz: float) -> np.ndarray:
    """The same cloud moved up by ``dz`` (a block standing on another one that tall)."""
    return cloud + np.array([0.0, 0.0, dz])


def test_a_block_on_another_is_found_on_it_and_its_neighbours_are_not(box_cloud):
    support = box_cloud((0.1, 0.0), (0.08, 0.08, 0.05), 10.0)
    on_top = _raised(box_cloud((0.11, 0.01), (0.04, 0.04, 0.04), 0.0, seed=1), 0.05)
    beside = box_cloud((0.22, 0.0), (0.04, 0.04, 0.08), 0.0, seed=2)  # taller, next to it
    on_the_neighbour = _raised(box_cloud((0.22, 0.0), (0.03, 0.03, 0.03), 0.0, seed=3), 0.08)
    others = [beside, on_top, on_the_neighbour]
    assert objects_on(support, others) == [1]
    assert objects_on(on_top, [support, beside]) == []  # what stands under it is not on it
    assert objects_on(beside, [support, on_top, on_the_neighbour]) == [2]


def test_a_stacked_block_is_grasped_with_the_pads_above_its_support(box_cloud):
    """The pads (reaching below the tool point) keep clear of the support's top face."""
    top = _raised(box_cloud((0.1, 0.0), (0.04, 0.04, 0.04), 0.0), 0.05)
    shape = object_shape(top)
    assert floor_height(shape) == pytest.approx(shape.bottom + SUPPORT_CLEARANCE)
    for candidate in grasp_candidates(top, np.array([0.3, -0.5, 0.9])):
        a = math.radians(candidate.pitch_deg)
        pad_bottom = candidate.position[2] - PAD_REACH * math.sin(a) - PAD_HALF_HEIGHT * math.cos(a)
        assert pad_bottom >= 0.05 + SUPPORT_CLEARANCE - 1e-6, candidate.pitch_deg
        assert candidate.position[2] <= shape.top
    on_table = object_shape(box_cloud((0.1, 0.0), (0.04, 0.04, 0.04), 0.0))
    assert floor_height(on_table) == TABLE_CLEARANCE
