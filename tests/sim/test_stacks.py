"""Stacks: a block standing on another is split from its support at the ledge, from the seed
images' camera and from the PR2's own head camera, for random sizes, offsets and colours."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from backend.bench.perception import random_stack_scene
from backend.identification.environment import RAW_3D_FEATURES
from sim.camera import render
from sim.observe import Observation, observe, observe_scene
from sim.perception import DEFAULT_PARAMS, extract_objects
from sim.robot import pr2
from sim.scene import Scene, load_scene, parse_scene
from sim.world import build_scene

RELATIONAL = ("r2", "r4", "r6")
FEATURE = {name: i for i, name in enumerate(RAW_3D_FEATURES)}
THREE_HIGH = parse_scene(
    {
        "blocks": [
            {"id": "a", "color": "green", "size": [0.08, 0.08, 0.05], "position": [0.0, 0.0]},
            {"id": "b", "color": "red", "size": [0.05, 0.05, 0.04], "position": [0.005, 0.0],
             "on": "a"},
            {"id": "c", "color": "blue", "size": [0.03, 0.03, 0.03], "position": [0.008, 0.0],
             "on": "b", "yaw": 20},
            {"id": "d", "color": "red", "size": [0.05, 0.05, 0.05], "position": [0.15, 0.0]},
        ]
    }
)


def _relational(name: str) -> Scene:
    return load_scene(f"sim/scenes/relational/{name}.json")


def _stacked(scene: Scene) -> set[str]:
    return {b.id for b in scene.blocks if b.on} | {b.on for b in scene.blocks if b.on}


def _assert_every_block_apart(scene: Scene, observation: Observation, min_iou: float) -> None:
    assert observation.missed == []
    assert observation.merged == {}
    assert len(observation.objects) == len(scene.blocks)  # nothing split twice, no phantoms
    assert min(observation.iou[b] for b in _stacked(scene)) >= min_iou
    for one, other in itertools.combinations(observation.objects, 2):
        assert not (one.mask & other.mask).any()  # each mask leaves out the other's pixels


def _feature(observation: Observation, block: str, name: str) -> float:
    return float(observation.objects[observation.matches[block]].features_3d[FEATURE[name]])


@pytest.mark.parametrize("name", RELATIONAL)
def test_stacks_split_from_the_head_camera_with_their_own_3d_features(name: str) -> None:
    scene = _relational(name)
    observation = observe_scene(scene)
    _assert_every_block_apart(scene, observation, min_iou=0.9)
    for upper in (b for b in scene.blocks if b.on):
        lower = scene.block(upper.on or "")
        floor = scene.base_height(upper.id)
        top = floor + upper.size[2]
        assert _feature(observation, lower.id, "height_3d") == pytest.approx(floor, abs=0.003)
        assert _feature(observation, lower.id, "centroid_z") == pytest.approx(floor / 2, abs=0.003)
        assert _feature(observation, upper.id, "height_3d") == pytest.approx(top, abs=0.003)
        centre = (floor + top) / 2
        assert _feature(observation, upper.id, "centroid_z") == pytest.approx(centre, abs=0.003)
        volume = _feature(observation, upper.id, "volume")
        assert volume == pytest.approx(np.prod(upper.size), rel=0.2)  # its own, not the stack's
        for axis, value in zip("xy", upper.position, strict=True):
            assert _feature(observation, upper.id, f"centroid_{axis}") == pytest.approx(
                value, abs=0.004
            )


@pytest.mark.parametrize("name", RELATIONAL)
def test_stacks_split_from_the_pr2_head_camera(pb_client: int, name: str) -> None:
    scene = _relational(name)
    bodies = build_scene(pb_client, scene)
    robot = pr2.load_pr2(pb_client)
    observation = observe(pb_client, scene, bodies, robot.head_camera())
    _assert_every_block_apart(scene, observation, min_iou=0.9)


@pytest.mark.parametrize(("seed", "same_colour"), [(0, False), (1, False), (2, True), (3, True)])
def test_random_stacks_split_whatever_their_colours(seed: int, same_colour: bool) -> None:
    """Random sizes, offsets, yaw and colours; ledges of 3 mm or more (narrower ones, about a
    pixel wide, are the documented limit)."""
    rng = np.random.default_rng(seed)
    scene = random_stack_scene(rng, same_colour=same_colour, min_ledge=0.003)
    assert any(b.on for b in scene.blocks)
    colours = {b.color == scene.block(b.on).color for b in scene.blocks if b.on}
    assert colours == {same_colour}
    _assert_every_block_apart(scene, observe_scene(scene), min_iou=0.85)


def test_a_three_block_stack_splits_into_three() -> None:
    observation = observe_scene(THREE_HIGH)
    _assert_every_block_apart(THREE_HIGH, observation, min_iou=0.85)
    heights = [_feature(observation, b, "height_3d") for b in "abc"]
    assert heights == pytest.approx([0.05, 0.09, 0.12], abs=0.003)


def test_each_cue_alone_splits_the_stacks_of_r2_and_without_both_they_merge(
    pb_client: int,
) -> None:
    scene = _relational("r2")  # two yellow cubes on wider green and blue blocks, two singles
    build_scene(pb_client, scene)
    frame = render(pb_client)

    def count(ledge: bool, colour: bool) -> int:
        params = dataclasses.replace(DEFAULT_PARAMS, split_stacks=ledge, split_by_colour=colour)
        return len(extract_objects(frame, params))

    assert [count(True, True), count(True, False), count(False, True)] == [6, 6, 6]
    assert count(False, False) == 4


@pytest.mark.parametrize(("lower", "upper"), [("white", "wood"), ("blue", "green")])
def test_a_block_covering_its_support_splits_by_colour(lower: str, upper: str) -> None:
    """No ledge to see: the upper block's footprint is its support's whole top face."""
    scene = parse_scene(
        {
            "blocks": [
                {"id": "a", "color": lower, "size": [0.05, 0.05, 0.05], "position": [-0.1, 0.0]},
                {"id": "b", "color": upper, "size": [0.05, 0.05, 0.04], "position": [-0.1, 0.0],
                 "on": "a"},
                {"id": "c", "color": upper, "size": [0.04, 0.04, 0.04], "position": [0.1, 0.05]},
            ]
        }
    )
    observation = observe_scene(scene)
    _assert_every_block_apart(scene, observation, min_iou=0.85)
    assert _feature(observation, "a", "height_3d") == pytest.approx(0.05, abs=0.003)
    assert _feature(observation, "b", "centroid_z") == pytest.approx(0.07, abs=0.003)
    no_colour = dataclasses.replace(DEFAULT_PARAMS, split_by_colour=False)
    assert len(extract_objects(observation.frame, no_colour)) == 2  # the ledge cue alone cannot
