"""Relational scenes: stacks in the scene format and in pybullet, relational descriptions from
the ground truth, the crowd's answers and the relational environments."""

from __future__ import annotations

import collections
import copy
import json

import numpy as np
import pytest

from backend.identification.model import IdentificationModel
from sim.crowd import (
    annotate_relational,
    make_crowd,
    relational_crowd_identifications,
    relational_dataset,
    relational_environment,
    relational_scenes,
)
from sim.descriptions import (
    RELATIONAL_DESCRIPTIONS_PATH,
    RELATIONS,
    descriptions_text,
    generate_relational_descriptions,
    load_relational_descriptions,
    relation_degrees,
    relational_report,
)
from sim.scene import SceneError, parse_scene
from sim.world import block_pose, build_scene, physics_client

STACK = {
    "name": "stack",
    "blocks": [
        {"id": "a", "color": "green", "size": [0.08, 0.08, 0.05], "position": [0.0, 0.0]},
        {"id": "b", "color": "red", "size": [0.04, 0.04, 0.04], "position": [0.01, 0.0],
         "on": "a"},
        {"id": "c", "color": "blue", "size": [0.03, 0.03, 0.03], "position": [0.012, 0.0],
         "on": "b"},
        {"id": "d", "color": "red", "size": [0.05, 0.05, 0.05], "position": [0.12, 0.0]},
    ],
}


@pytest.fixture(scope="module")
def dataset():
    return relational_dataset()


# ----------------------------------------------------------------------------- scene format


def test_stacked_blocks_parse_and_round_trip() -> None:
    scene = parse_scene(STACK)
    assert scene.block("b").on == "a" and scene.block("d").on is None
    assert scene.base_height("c") == pytest.approx(0.09)
    assert scene.base_height("d") == 0.0
    assert parse_scene(scene.to_dict()) == scene
    assert "on" not in scene.block("d").to_dict()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda s: s["blocks"][1].update(on="zz"), "not a block listed before it"),
        (lambda s: s["blocks"].insert(0, s["blocks"].pop(1)), "not a block listed before it"),
        (lambda s: s["blocks"][1].update(position=[0.03, 0.0]), "not inside the top of block 'a'"),
        (lambda s: s["blocks"][1].update(on=3), "'on' must be the id"),
        (lambda s: s["blocks"][3].update(position=[0.05, 0.0]), "overlaps block 'a'"),
    ],
)
def test_bad_stacks_are_refused_with_the_reason(change, message) -> None:
    data = copy.deepcopy(STACK)
    change(data)
    with pytest.raises(SceneError, match=message):
        parse_scene(data)


def test_pybullet_builds_a_stack_that_stays_up() -> None:
    import pybullet as p

    scene = parse_scene(STACK)
    with physics_client() as client:
        bodies = build_scene(client, scene)
        start = {b: block_pose(client, bodies[b]).position for b in ("a", "b", "c")}
        for _ in range(480):  # 2 s of simulated time
            p.stepSimulation(physicsClientId=client)
        end = {b: block_pose(client, bodies[b]).position for b in ("a", "b", "c")}
    assert start["c"][2] - start["a"][2] == pytest.approx(0.025 + 0.04 + 0.015, abs=1e-6)
    for b in ("a", "b", "c"):
        np.testing.assert_allclose(end[b], start[b], atol=2e-3)


# ----------------------------------------------------------------------------- descriptions


def test_relation_degrees_follow_the_ground_truth() -> None:
    scene = parse_scene(STACK)
    on = relation_degrees(scene, "on")
    assert on[1, 0] == 1.0 and on[2, 1] == 1.0 and on[0, 1] < 0.01 and on[3, 0] < 0.01
    left = relation_degrees(scene, "left_of")
    assert left[0, 3] > 0.9 and left[3, 0] < 0.01  # a is left of d, not the other way round
    assert left[1, 0] < 0.01  # a block standing on another is not beside it


def test_committed_relational_descriptions_are_the_generated_ones() -> None:
    scenes = relational_scenes()
    generated = {n: generate_relational_descriptions(s) for n, s in scenes.items()}
    text = descriptions_text(generated).replace('"seed": 2016', '"seed": null')
    text = text.replace('"sim.descriptions"', '"sim.descriptions (relational)"')
    assert RELATIONAL_DESCRIPTIONS_PATH.read_text(encoding="utf-8") == text
    loaded = load_relational_descriptions()
    assert sum(map(len, loaded.values())) == sum(map(len, generated.values())) >= 40
    relations = collections.Counter(
        w for ds in loaded.values() for d in ds for w in d.symbols if w in RELATIONS
    )
    assert set(relations) == set(RELATIONS)
    # Some blocks have no plain description that singles them out, but a relational one.
    reports = [relational_report(scenes[n], ds) for n, ds in loaded.items()]
    assert sum(r["no_plain_description"] for r in reports) >= 3


def test_the_crowd_mostly_picks_the_intended_block_and_is_seeded() -> None:
    descriptions = load_relational_descriptions()
    answers = relational_crowd_identifications(descriptions=descriptions)
    assert answers == relational_crowd_identifications(descriptions=descriptions)
    intended = {(n, d.symbols): d.intended for n, ds in descriptions.items() for d in ds}
    exact = np.mean([a.selected == (intended[(a.environment, a.description)],) for a in answers])
    assert 0.85 < exact < 1.0  # people, even simulated ones, sometimes disagree
    scene = relational_scenes()["r2"]
    annotator = make_crowd(1)[0]
    with pytest.raises(ValueError, match="one relation"):
        annotate_relational(annotator, scene, ("yellow", "on"), np.random.default_rng(0))


def test_relational_environment_is_perceived_with_every_stack_split() -> None:
    scene = relational_scenes()["r2"]
    env = relational_environment(scene)
    assert sorted(env.object_ids) == sorted(scene.block_ids)

    def column(name: str) -> dict[str, float]:
        return dict(zip(env.object_ids, env.column(name), strict=True))

    y, z, height = column("y"), column("centroid_z"), column("height_3d")
    for upper, lower in (("b", "a"), ("e", "d")):  # 4 cm cubes on 5 cm tall blocks
        assert y[upper] < y[lower]  # the block on top appears higher in the image
        assert z[upper] == pytest.approx(0.05 + 0.02, abs=0.004)
        assert z[lower] == pytest.approx(0.025, abs=0.004)
        assert height[lower] == pytest.approx(0.05, abs=0.003)  # its own top, not the stack's
        assert height[upper] == pytest.approx(0.09, abs=0.003)
    assert json.dumps(env.features.tolist())  # finite numbers only


def test_a_model_trained_on_plain_and_relational_data_reads_relations(dataset) -> None:
    """Held out one stack scene at a time, "on <support colour>" picks the block on the support.

    The plain data here is 2D only, so ``on`` uses its image features alone (``stack_2d``). In
    held-out r4, "on red" is a near tie between b (on the red block) and f (a green block right
    behind the red block e, so above it in the image): 0.360 to 0.363 with the perceived
    environments, 0.425 to 0.326 with the renderer's masks and ground truth 3D used before.
    """
    from backend.identification.synthetic import random_dataset

    plain = random_dataset(np.random.default_rng(0), 20, descriptions_per_environment=20)
    cases = {"r2": {"on green": "b", "on blue": "e"}, "r4": {"on red": "b", "on green": "d"},
             "r6": {"on blue": "b"}}
    right = 0
    for held_out, expected in cases.items():
        train_envs = {n: e for n, e in dataset.environments.items() if n != held_out}
        kept = [i for i in dataset.identifications if i.environment != held_out]
        train = type(dataset)({**plain.environments, **train_envs}, [*plain.identifications, *kept])
        model = IdentificationModel().fit(train)
        env = dataset.environments[held_out]
        for text, block in expected.items():
            p = model.predict_proba(env, text)
            right += env.object_ids[int(np.argmax(p))] == block
            assert p[env.object_ids.index(block)] > 0.3  # never far off
    assert right >= 4  # of 5
