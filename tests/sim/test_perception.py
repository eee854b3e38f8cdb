"""Object extraction from the head camera: found blocks, mask quality, 3D features, robustness."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from backend.identification.environment import RAW_2D_FEATURES, RAW_3D_FEATURES
from sim.camera import render
from sim.generate import random_scene
from sim.observe import match_objects
from sim.perception import (
    PerceptionError,
    environment_from_objects,
    extract_objects,
    fit_table_plane,
)
from sim.scene import parse_scene
from sim.world import TABLE, _box, build_floor, build_scene, build_table

ISOLATED = parse_scene(
    {
        "blocks": [
            {"id": "a", "color": "red", "size": [0.05, 0.05, 0.10], "position": [-0.2, 0.05]},
            {
                "id": "b",
                "color": "wood",
                "size": [0.10, 0.04, 0.04],
                "position": [0.05, -0.1],
                "yaw": 30,
            },
            {"id": "c", "color": "white", "size": [0.03, 0.03, 0.03], "position": [0.25, 0.15]},
        ]
    }
)


def _truth_3d(block_size: tuple[float, float, float]) -> tuple[float, float, float]:
    sx, sy, sz = block_size
    return sz, max(sx, sy), min(sx, sy)


@pytest.mark.parametrize("seed", range(6))
def test_generated_scenes_every_block_found_with_good_masks(pb_client: int, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    scene = random_scene(rng, int(rng.integers(3, 11)))
    bodies = build_scene(pb_client, scene)
    frame = render(pb_client)
    objects = extract_objects(frame)
    matching = match_objects(frame, objects, bodies)
    assert matching.missed == []
    assert matching.merged == {}
    assert len(objects) == len(scene.blocks)  # no split blocks, no phantom objects
    ious = np.array(list(matching.iou.values()))
    assert np.median(ious) >= 0.9
    assert ious.min() >= 0.75


def test_extraction_never_reads_the_segmentation(pb_client: int) -> None:
    build_scene(pb_client, ISOLATED)
    frame = render(pb_client)
    scrambled = dataclasses.replace(
        frame, segmentation=np.random.default_rng(0).integers(-1, 9, frame.segmentation.shape)
    )
    first, second = extract_objects(frame), extract_objects(scrambled)
    assert len(first) == len(second) == 3
    for a, b in zip(first, second, strict=True):
        assert np.array_equal(a.mask, b.mask)


def test_3d_features_measure_the_blocks(pb_client: int) -> None:
    bodies = build_scene(pb_client, ISOLATED)
    frame = render(pb_client)
    objects = extract_objects(frame)
    matching = match_objects(frame, objects, bodies)
    names = list(RAW_3D_FEATURES)
    for block in ISOLATED.blocks:
        features = objects[matching.matches[block.id]].features_3d
        height, long_side, short_side = _truth_3d(block.size)
        assert features[names.index("height_3d")] == pytest.approx(height, abs=0.004)
        assert features[names.index("extent_long")] == pytest.approx(long_side, abs=0.008)
        assert features[names.index("extent_short")] == pytest.approx(short_side, abs=0.008)
        centre = features[[names.index(f"centroid_{a}") for a in "xyz"]]
        assert centre == pytest.approx((*block.position, height / 2), abs=0.008)
        volume = features[names.index("volume")]
        assert volume == pytest.approx(np.prod(block.size), rel=0.35)


def test_objects_are_sorted_left_to_right(pb_client: int) -> None:
    bodies = build_scene(pb_client, ISOLATED)
    frame = render(pb_client)
    objects = extract_objects(frame)
    matching = match_objects(frame, objects, bodies)
    assert [matching.matches[b] for b in ("a", "b", "c")] == [0, 1, 2]  # x = -0.2, 0.05, 0.25


def test_table_plane_is_found_not_the_floor(pb_client: int) -> None:
    build_scene(pb_client, ISOLATED)
    frame = render(pb_client)
    plane = fit_table_plane(frame)
    assert plane is not None
    up = frame.camera.rotation() @ plane.normal
    assert up == pytest.approx((0.0, 0.0, 1.0), abs=0.01)
    assert plane.offset == pytest.approx(frame.camera.eye[2], abs=0.003)


def test_robot_beside_the_table_is_not_an_object(pb_client: int) -> None:
    """Boxes where the PR2's arms and body are (beside, in front of the top) are ignored."""
    bodies = build_scene(pb_client, ISOLATED)
    half_x = TABLE.size_x / 2
    # Tall "arms" on either side of the table, rising 0.3 m above the top, and a "gripper" hanging
    # just in front of the near edge at block height.
    _box(pb_client, (0.05, 0.08, 0.5), (half_x + 0.08, 0.0, 0.3 - 0.5), (0.8, 0.8, 0.8))
    _box(pb_client, (0.05, 0.08, 0.5), (-half_x - 0.08, 0.05, 0.3 - 0.5), (0.3, 0.3, 0.3))
    _box(pb_client, (0.04, 0.03, 0.04), (0.2, -TABLE.size_y / 2 - 0.05, 0.05), (0.8, 0.1, 0.1))
    frame = render(pb_client)
    objects = extract_objects(frame)
    matching = match_objects(frame, objects, bodies)
    assert len(objects) == 3
    assert sorted(matching.matches) == ["a", "b", "c"]


def test_empty_table_has_no_objects(pb_client: int) -> None:
    build_floor(pb_client)
    build_table(pb_client)
    assert extract_objects(render(pb_client)) == []


def test_environment_holds_2d_and_3d_features(pb_client: int) -> None:
    build_scene(pb_client, ISOLATED)
    frame = render(pb_client)
    objects = extract_objects(frame)
    env = environment_from_objects(frame, objects, "iso", ["a", "b", "c"], category=3)
    assert env.feature_names == RAW_2D_FEATURES + RAW_3D_FEATURES
    assert env.features.shape == (3, len(RAW_2D_FEATURES) + len(RAW_3D_FEATURES))
    assert np.all(np.diff(env.column("x")) > 0)
    assert env.column("height_3d")[0] > 2 * env.column("height_3d")[2]  # tall red vs small white
    flat = environment_from_objects(frame, objects, "iso", ["a", "b", "c"], include_3d=False)
    assert flat.feature_names == RAW_2D_FEATURES
    with pytest.raises(PerceptionError, match="3 objects but 2 ids"):
        environment_from_objects(frame, objects, "iso", ["a", "b"])


def test_malformed_frame_is_rejected(pb_client: int) -> None:
    build_scene(pb_client, ISOLATED)
    frame = render(pb_client)
    with pytest.raises(PerceptionError, match="depth map"):
        extract_objects(dataclasses.replace(frame, depth=frame.depth[:100]))


def test_the_smallest_blocks_are_found_even_far_away(pb_client: int) -> None:
    """1 cm cubes (the smallest valid block) at the near and far corners and the centre."""
    scene = parse_scene(
        {
            "blocks": [
                {"id": i, "color": c, "size": [0.01, 0.01, 0.01], "position": xy}
                for i, c, xy in (
                    ("near", "white", [0.3, -0.22]),
                    ("far", "wood", [-0.33, 0.24]),
                    ("mid", "red", [0.0, 0.0]),
                )
            ]
        }
    )
    bodies = build_scene(pb_client, scene)
    frame = render(pb_client)
    objects = extract_objects(frame)
    matching = match_objects(frame, objects, bodies)
    assert matching.missed == [] and len(objects) == 3
    assert min(matching.iou.values()) >= 0.75


def test_a_small_block_peeking_out_behind_another_is_not_merged(pb_client: int) -> None:
    """A 1 cm cube 2 cm behind a low block shows only its top; it stays an object of its own."""
    scene = parse_scene(
        {
            "blocks": [
                {"id": "big", "color": "red", "size": [0.05, 0.05, 0.03], "position": [0, 0]},
                {
                    "id": "tiny",
                    "color": "white",
                    "size": [0.01, 0.01, 0.01],
                    "position": [0.0, 0.05],
                },
            ]
        }
    )
    bodies = build_scene(pb_client, scene)
    frame = render(pb_client)
    objects = extract_objects(frame)
    matching = match_objects(frame, objects, bodies)
    assert matching.merged == {}
    assert matching.missed == [] and len(objects) == 2
