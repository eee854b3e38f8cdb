"""observe_scene: extracted objects carry their block's id; unmatched and missed are reported."""

from __future__ import annotations

import numpy as np

from sim.generate import random_scene
from sim.observe import object_ids_for, observe_scene
from sim.perception import ExtractionParams
from sim.scene import parse_scene
from sim.world import _box, build_scene

SCENE = parse_scene(
    {
        "name": "obs",
        "category": 4,
        "blocks": [
            {"id": "left", "color": "blue", "size": [0.05, 0.05, 0.05], "position": [-0.2, 0.0]},
            {"id": "mid", "color": "yellow", "size": [0.04, 0.04, 0.1], "position": [0.0, 0.1]},
            {"id": "right", "color": "green", "size": [0.1, 0.04, 0.04], "position": [0.2, -0.1]},
        ],
    }
)


def test_objects_are_named_by_their_blocks() -> None:
    observation = observe_scene(SCENE)
    assert observation.missed == []
    assert observation.object_ids == ("left", "mid", "right")
    env = observation.environment
    assert env is not None and env.name == "obs" and env.category == 4
    for block_id, index in observation.matches.items():
        mask = observation.objects[index].mask
        seg = observation.frame.segmentation == observation.bodies[block_id]
        assert (mask & seg).sum() / (mask | seg).sum() == observation.iou[block_id]
        assert observation.iou[block_id] >= 0.9


def test_an_object_that_is_no_block_gets_an_x_id(pb_client: int) -> None:
    bodies = build_scene(pb_client, SCENE)
    _box(pb_client, (0.03, 0.03, 0.03), (0.25, 0.2, 0.03), (0.9, 0.2, 0.2))  # not in the scene
    observation = observe_scene(SCENE, client=pb_client, bodies=bodies)
    assert sorted(observation.object_ids) == ["left", "mid", "right", "x1"]
    assert observation.missed == []


def test_blocks_extraction_misses_are_listed() -> None:
    blind = ExtractionParams(min_cluster_pixels=10**6)
    observation = observe_scene(SCENE, params=blind)
    assert observation.objects == []
    assert observation.environment is None
    assert observation.missed == ["left", "mid", "right"]


def test_observe_builds_into_a_given_client(pb_client: int) -> None:
    scene = random_scene(np.random.default_rng(3), 5)
    observation = observe_scene(scene, client=pb_client)
    assert sorted(observation.object_ids) == sorted(scene.block_ids)
    assert set(observation.bodies) == set(scene.block_ids)


def test_object_ids_number_the_unmatched() -> None:
    from sim.observe import Matching

    matching = Matching({"a": 2, "b": 0}, {}, [], {})
    assert object_ids_for(matching, 4) == ["b", "x1", "a", "x2"]
