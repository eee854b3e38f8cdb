"""The 22 paper environments: names, categories, the categories' themes, spacing and workspace."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim.scene import WORKSPACE, load_scene, paper_scene_paths

EXPECTED_NAMES = [f"e{c}_{i}" for c in range(1, 5) for i in range(1, 6)] + ["e5_1", "e5_2"]
MIN_GAP = 0.015


def _segment_distances(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from each point to the boundary of a polygon, shape (n_points,)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.einsum("pkd,kd->pk", points[:, None, :] - a[None], ab) / np.einsum("kd,kd->k", ab, ab)
    closest = a[None] + np.clip(t, 0, 1)[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=2).min(axis=1)


def _footprint_gap(p: np.ndarray, q: np.ndarray) -> float:
    """Distance between two non-overlapping convex footprints."""
    return float(min(_segment_distances(p, q).min(), _segment_distances(q, p).min()))


def _scenes() -> dict:
    return {path.stem: load_scene(path) for path in paper_scene_paths()}


def test_there_are_the_22_named_environments() -> None:
    assert [p.stem for p in paper_scene_paths()] == EXPECTED_NAMES


@pytest.mark.parametrize("path", paper_scene_paths(), ids=lambda p: p.stem)
def test_scene_loads_with_its_name_and_category(path) -> None:
    scene = load_scene(path)
    raw = json.loads(path.read_text())
    assert scene.name == path.stem == raw["name"]
    assert scene.category == int(path.stem[1])


@pytest.mark.parametrize("path", paper_scene_paths(), ids=lambda p: p.stem)
def test_blocks_are_apart_and_inside_the_workspace(path) -> None:
    scene = load_scene(path)
    footprints = [b.footprint() for b in scene.blocks]
    for fp in footprints:
        assert np.all(np.abs(fp[:, 0]) <= WORKSPACE.half_x)
        assert np.all(np.abs(fp[:, 1]) <= WORKSPACE.half_y)
    for i in range(len(footprints)):
        for j in range(i + 1, len(footprints)):
            assert _footprint_gap(footprints[i], footprints[j]) >= MIN_GAP - 1e-9, (
                scene.blocks[i].id,
                scene.blocks[j].id,
            )


def test_categories_follow_the_papers_themes() -> None:
    scenes = _scenes()
    by_category: dict[int, list] = {}
    for scene in scenes.values():
        by_category.setdefault(scene.category, []).append(scene)
    assert {c: len(v) for c, v in by_category.items()} == {1: 5, 2: 5, 3: 5, 4: 5, 5: 2}
    for scene in by_category[1]:
        assert len(scene.blocks) == 3 and len({b.color for b in scene.blocks}) == 3
    for scene in by_category[2]:
        assert len({b.color for b in scene.blocks}) == 1
    for scene in by_category[3]:
        assert len({b.color for b in scene.blocks}) == 2
    for scene in by_category[4]:
        colors = [b.color for b in scene.blocks]
        assert len(set(colors)) < len(colors), "category 4 repeats colours so position must help"
    most_elsewhere = max(len(s.blocks) for c in (1, 2, 3, 4) for s in by_category[c])
    for scene in by_category[5]:
        assert len(scene.blocks) >= max(10, 2 * most_elsewhere)
