"""Seeded random block worlds: cubes, standing bars and lying bars, at least 1 cm apart.

Every block lies inside the workspace (so within the robot's reach) and every side a gripper closes
across is at most 6 cm. ``random_scene(np.random.default_rng(seed), n_blocks)`` is reproducible.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sim.scene import COLORS, WORKSPACE, Block, Scene, Workspace, parse_scene

#: Shapes: cube (s, s, s), standing bar (s, s, l), lying bar (l, s, s); s = side, l = length.
SHAPES: tuple[str, ...] = ("cube", "standing", "lying")
SIDE_RANGE = (0.03, 0.06)
LENGTH_RANGE = (0.08, 0.12)
MIN_GAP = 0.01
MAX_TRIES = 2000
POSITION_ROUNDING = 0.0005  # metres: positions are rounded to millimetres


class GenerationError(RuntimeError):
    """No valid scene was found (too many blocks for the workspace)."""


def polygon_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest distance between two non-overlapping convex polygons (vertices (n, 2) in order)."""
    return min(_vertex_edge_distance(a, b), _vertex_edge_distance(b, a))


def _vertex_edge_distance(points: np.ndarray, polygon: np.ndarray) -> float:
    starts = polygon
    edges = np.roll(polygon, -1, axis=0) - starts  # (E, 2)
    rel = points[:, None, :] - starts[None, :, :]  # (P, E, 2)
    t = np.clip(np.sum(rel * edges, axis=2) / np.sum(edges * edges, axis=1), 0.0, 1.0)
    nearest = starts[None] + t[..., None] * edges[None]
    return float(np.min(np.linalg.norm(points[:, None, :] - nearest, axis=2)))


def min_gap(scene: Scene) -> float:
    """The smallest distance between the footprints of any two blocks (inf for one block)."""
    prints = [b.footprint() for b in scene.blocks]
    gaps = [
        polygon_gap(prints[i], prints[j])
        for i in range(len(prints))
        for j in range(i + 1, len(prints))
    ]
    return min(gaps, default=float("inf"))


def random_size(rng: np.random.Generator, shape: str) -> tuple[float, float, float]:
    """A block size (x, y, z before yaw) of the given shape, rounded to millimetres."""
    side = round(float(rng.uniform(*SIDE_RANGE)), 3)
    length = round(float(rng.uniform(*LENGTH_RANGE)), 3)
    if shape == "cube":
        return (side, side, side)
    if shape == "standing":
        return (side, side, length)
    if shape == "lying":
        return (length, side, side)
    raise ValueError(f"unknown shape {shape!r}; use one of {', '.join(SHAPES)}")


def _random_block(rng: np.random.Generator, block_id: str, ws: Workspace) -> Block:
    shape = SHAPES[rng.integers(len(SHAPES))]
    size = random_size(rng, shape)
    # The footprint's corners lie within this of the centre at any yaw; rounding the centre to
    # millimetres may move it 0.5 mm, so the range keeps that much more from the edge.
    radius = float(np.hypot(size[0], size[1])) / 2 + POSITION_ROUNDING
    x = round(float(rng.uniform(-ws.half_x + radius, ws.half_x - radius)), 3)
    y = round(float(rng.uniform(-ws.half_y + radius, ws.half_y - radius)), 3)
    yaw = round(float(rng.uniform(0.0, 180.0)), 1)
    color = list(COLORS)[rng.integers(len(COLORS))]
    return Block(block_id, size, (x, y), yaw, color)


def _fits(block: Block, placed: list[Block], gap: float) -> bool:
    footprint = block.footprint()
    for other in placed:
        centre_distance = np.hypot(
            block.position[0] - other.position[0], block.position[1] - other.position[1]
        )
        reach = (np.hypot(*block.size[:2]) + np.hypot(*other.size[:2])) / 2
        if centre_distance > reach + gap:
            continue
        if (
            _overlaps(footprint, other.footprint())
            or polygon_gap(footprint, other.footprint()) < gap
        ):
            return False
    return True


def _overlaps(a: np.ndarray, b: np.ndarray) -> bool:
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        axes = np.column_stack([-edges[:, 1], edges[:, 0]])
        pa, pb = a @ axes.T, b @ axes.T
        separated = (pa.max(axis=0) <= pb.min(axis=0)) | (pb.max(axis=0) <= pa.min(axis=0))
        if np.any(separated):
            return False
    return True


def random_scene(
    rng: np.random.Generator,
    n_blocks: int,
    name: str | None = None,
    gap: float = MIN_GAP,
    workspace: Workspace = WORKSPACE,
) -> Scene:
    """A valid random scene of ``n_blocks`` blocks (ids a, b, c...) at least ``gap`` m apart."""
    if not 1 <= n_blocks <= 26:
        raise ValueError(f"n_blocks must be in 1..26, got {n_blocks}")
    placed: list[Block] = []
    for _ in range(MAX_TRIES):
        candidate = _random_block(rng, chr(ord("a") + len(placed)), workspace)
        if _fits(candidate, placed, gap):
            placed.append(candidate)
            if len(placed) == n_blocks:
                data: dict[str, Any] = {"blocks": [b.to_dict() for b in placed]}
                if name is not None:
                    data["name"] = name
                return parse_scene(data, workspace)  # validated like any user scene
    raise GenerationError(f"could not place {n_blocks} blocks {gap} m apart in {MAX_TRIES} tries")
