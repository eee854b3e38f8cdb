"""The paper's grasp heuristic (section IV-D-2) on an extracted point cloud.

The closing direction d is the horizontal unit vector minimising the object's thickness
``max(P @ d) - min(P @ d)`` over the points P. The grasp position is the cloud's mean height
(raised so the pads clear the table, kept below the top) above the centre of the cloud's extent
along d and its perpendicular: the head camera sees only an object's top and front faces, so the
horizontal mean of the cloud lies up to half a block towards the camera. The fingers close along
d and the gripper approaches perpendicular to d, tilted down from above.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: Candidate angles for d: the thickness has period pi, so [0, pi) at 0.5 degree steps.
ANGLE_STEPS = 360
#: Widest object the open gripper (pad gap ~8.4 cm) closes around with some margin.
MAX_GRASP_WIDTH = 0.075
#: A block this much taller than it is thick is "tall": approach it nearly horizontally.
TALL_RATIO = 1.4
#: Approach pitches [deg below horizontal] to try, in order (a probe: 60 for cubes and lying
#: bars, 0-15 for tall blocks); steeper ones are fallbacks.
CUBE_PITCHES = (60.0, 75.0, 90.0, 45.0)
TALL_PITCHES = (15.0, 30.0, 45.0, 60.0)
#: Objects nearer the shoulder than this (horizontally), tall ones too, are grasped from steeply
#: above first: the folded arm cannot bring the gripper in at a shallow angle.
NEAR_REACH = 0.45
NEAR_PITCHES = (90.0, 75.0, 60.0, 45.0)
NEAR_TALL_PITCHES = (90.0, 15.0, 30.0, 45.0)
#: The pads reach this far beyond the tool point along the approach, and this far to either
#: side of it across the palm: the pad bottoms must stay clear of the table.
PAD_REACH = 0.019
PAD_HALF_HEIGHT = 0.0105
TABLE_CLEARANCE = 0.004
#: Grasp at least this far below the object's top, so the pads hold it.
BELOW_TOP = 0.008
#: An object whose lowest point is this high above the table stands on another one (a stack);
#: its pads then keep clear of the support's top (planned as an obstacle inflated by 5 mm) by
#: this much.
RAISED_BOTTOM = 0.02
SUPPORT_CLEARANCE = 0.009
#: Another object stands on this one if its lowest point is at most STACK_TOLERANCE below this
#: one's top and the middle of its footprint is over this one's, grown by FOOTPRINT_MARGIN.
STACK_TOLERANCE = 0.012
FOOTPRINT_MARGIN = 0.01
#: The open fingers leave room for an object this far behind the tool point (towards the palm);
#: deeper, the finger links converge (measured on the converted model, 1 cm clearance).
FREE_DEPTH = 0.025


class GraspError(ValueError):
    """The point cloud cannot be grasped (empty, or wider than the gripper in every direction)."""


@dataclass(frozen=True)
class GraspCandidate:
    """Where and how to grasp: tool point, closing axis d, horizontal approach, pitch."""

    position: np.ndarray  # (3,) world frame: the pads' centre
    closing: np.ndarray  # (3,) unit, horizontal: the fingers close along it
    approach_xy: np.ndarray  # (3,) unit, horizontal, perpendicular to closing
    pitch_deg: float  # approach tilted down by this much
    width: float  # object's extent along closing [m]

    @property
    def approach(self) -> np.ndarray:
        """Unit approach direction (from the pre-grasp towards the object)."""
        a = math.radians(self.pitch_deg)
        return math.cos(a) * self.approach_xy - math.sin(a) * np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class ObjectShape:
    """The heuristic's reading of a point cloud: thin direction, extents, mean, top height."""

    mean: np.ndarray  # (3,)
    closing: np.ndarray  # (3,) unit horizontal: the thinnest direction d
    width: float  # thickness along closing
    length: float  # extent along the horizontal perpendicular to closing
    top: float  # highest point z
    bottom: float  # lowest point z
    centre: np.ndarray  # (3,) centre of the bounding box along (closing, perpendicular, z)

    @property
    def height(self) -> float:
        """Vertical extent of the cloud."""
        return self.top - self.bottom

    @property
    def is_tall(self) -> bool:
        """Taller than thick by TALL_RATIO: approach it nearly horizontally."""
        return self.height > TALL_RATIO * max(self.width, self.length)

    def box(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Bounding box along (closing, perpendicular, z): centre, full size, yaw of closing."""
        return self.centre, np.array([self.width, self.length, self.height]), self.yaw

    @property
    def yaw(self) -> float:
        """Angle [rad] of the closing direction in the table plane."""
        return math.atan2(self.closing[1], self.closing[0])


def thinnest_direction(points: np.ndarray, steps: int = ANGLE_STEPS) -> tuple[np.ndarray, float]:
    """argmin over horizontal unit d of max(P d) - min(P d): returns (d as (3,), thickness)."""
    xy = _hull_vertices(_horizontal(points))
    angles = np.arange(steps) * (math.pi / steps)
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)  # (steps, 2)
    projected = xy @ directions.T  # (n, steps)
    thickness = projected.max(axis=0) - projected.min(axis=0)
    best = int(np.argmin(thickness))
    d = directions[best]
    return np.array([d[0], d[1], 0.0]), float(thickness[best])


def _hull_vertices(xy: np.ndarray) -> np.ndarray:
    """The corners of the points' 2D convex hull: every projection's max and min lie at one, so
    the thickness over them is exact, and there are tens of them instead of hundreds of points."""
    if len(xy) < 4:
        return xy
    import cv2

    index = cv2.convexHull(xy.astype(np.float32), returnPoints=False)
    return xy[np.asarray(index).ravel()]


def _horizontal(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise GraspError(f"need a non-empty (N, 3) point cloud, got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise GraspError("the point cloud has non-finite coordinates")
    return points[:, :2]


def object_shape(points: np.ndarray) -> ObjectShape:
    """Thin direction, extents, mean and height range of an object's point cloud."""
    closing, width = thinnest_direction(points)
    xy = _horizontal(points)
    d, e = closing[:2], np.array([-closing[1], closing[0]])
    along_d, along_e = xy @ d, xy @ e
    mid_d = (along_d.max() + along_d.min()) / 2
    mid_e = (along_e.max() + along_e.min()) / 2
    top, bottom = float(np.max(points[:, 2])), float(np.min(points[:, 2]))
    return ObjectShape(
        mean=np.asarray(points, dtype=np.float64).mean(axis=0),
        closing=closing,
        width=width,
        length=float(along_e.max() - along_e.min()),
        top=top,
        bottom=bottom,
        centre=np.array([*(mid_d * d + mid_e * e), (top + bottom) / 2]),
    )


def floor_height(shape: ObjectShape) -> float:
    """Height the pads must stay above: the table top, or for a block on another block the top
    of its support (where the block's cloud ends) plus SUPPORT_CLEARANCE."""
    if shape.bottom >= RAISED_BOTTOM:
        return shape.bottom + SUPPORT_CLEARANCE
    return TABLE_CLEARANCE


def grasp_height(shape: ObjectShape, pitch_deg: float) -> float:
    """Tool-point height: the cloud's mean, raised so the pads clear the table (or the block's
    support), below the top."""
    a = math.radians(pitch_deg)
    pad_drop = PAD_REACH * math.sin(a) + PAD_HALF_HEIGHT * math.cos(a)
    lowest = floor_height(shape) + pad_drop
    highest = shape.top - BELOW_TOP
    return float(min(max(shape.mean[2], lowest), max(highest, lowest)))


def grasp_candidates(points: np.ndarray, reach_from: np.ndarray) -> list[GraspCandidate]:
    """Grasps of an object, best first: closing along the thinnest direction d (then, if the
    object is narrow enough that way too, along the perpendicular), approaching from the side of
    ``reach_from`` (the shoulder), at each of the shape's pitches."""
    shape = object_shape(points)
    if shape.width > MAX_GRASP_WIDTH:
        raise GraspError(
            f"the object is {shape.width * 100:.1f} cm thick at its thinnest; "
            f"the gripper closes around at most {MAX_GRASP_WIDTH * 100:.1f} cm"
        )
    towards = shape.mean[:2] - np.asarray(reach_from, dtype=np.float64)[:2]
    closings = [(shape.closing, shape.width)]
    perpendicular = np.array([-shape.closing[1], shape.closing[0], 0.0])
    if shape.length <= MAX_GRASP_WIDTH:
        closings.append((perpendicular, shape.length))
        # either way fits: approach along the arm's reach first (closing across it)
        closings.sort(key=lambda c: -abs(float(np.array([-c[0][1], c[0][0]]) @ towards)))
    if np.linalg.norm(towards) < NEAR_REACH:
        pitches = NEAR_TALL_PITCHES if shape.is_tall else NEAR_PITCHES
    else:
        pitches = TALL_PITCHES if shape.is_tall else CUBE_PITCHES
    out = []
    for pitch in pitches:
        for closing, width in closings:
            approach_xy = np.array([-closing[1], closing[0], 0.0])
            if approach_xy[:2] @ towards < 0:
                approach_xy = -approach_xy
            position = np.array([*shape.centre[:2], grasp_height(shape, pitch)])
            candidate = GraspCandidate(position, closing, approach_xy, pitch, width)
            out.append(_within_free_depth(candidate, np.asarray(points), shape))
    return out


def _within_free_depth(
    grasp: GraspCandidate, points: np.ndarray, shape: ObjectShape
) -> GraspCandidate:
    """Move the grasp back along the approach until no point reaches deeper than FREE_DEPTH
    behind the tool point (towards the palm), where the fingers converge."""
    a = grasp.approach
    reach = float(np.max((grasp.position - points) @ a))
    shift = max(0.0, reach - FREE_DEPTH)
    if shift == 0.0:
        return grasp
    position = grasp.position - shift * a
    position[2] = min(max(position[2], grasp_height(shape, grasp.pitch_deg)), shape.top - BELOW_TOP)
    return GraspCandidate(position, grasp.closing, grasp.approach_xy, grasp.pitch_deg, grasp.width)


def objects_on(target: np.ndarray, others: Sequence[np.ndarray]) -> list[int]:
    """Indices of the clouds in ``others`` that stand on the object whose cloud is ``target``:
    their lowest point is near its top or above, and the middle of their footprint lies over its
    footprint. Pulling ``target`` out would drop them."""
    shape = object_shape(target)
    d, e = shape.closing[:2], np.array([-shape.closing[1], shape.closing[0]])
    half = np.array([shape.width, shape.length]) / 2 + FOOTPRINT_MARGIN
    on = []
    for i, cloud in enumerate(others):
        cloud = np.asarray(cloud, dtype=np.float64)
        if len(cloud) == 0 or float(cloud[:, 2].min()) < shape.top - STACK_TOLERANCE:
            continue
        offsets = (cloud[:, :2] - shape.centre[:2]) @ np.stack([d, e], axis=1)  # (n, 2)
        middle = (offsets.max(axis=0) + offsets.min(axis=0)) / 2
        if np.all(np.abs(middle) <= half):
            on.append(i)
    return on
