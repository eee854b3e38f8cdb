"""Headless end to end: the PR2 sees a generated scene, identifies the described block, grasps."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from backend.cli import main
from backend.identification.model import IdentificationModel
from backend.identification.synthetic import random_dataset
from sim.generate import random_scene
from sim.scene import Scene


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    """A model trained on synthetic identifications (nothing here is human data)."""
    data = random_dataset(np.random.default_rng(0), 30, descriptions_per_environment=20)
    path = tmp_path_factory.mktemp("model") / "model.json"
    IdentificationModel().fit(data).save(path)
    return path


def _one_red_block_scene(seed: int) -> tuple[Scene, str]:
    """A generated scene recoloured so exactly one block is red (the answer to "red")."""
    scene = random_scene(np.random.default_rng(seed), 5)
    others = ["blue", "green", "white", "yellow"]
    red = scene.blocks[2].id
    blocks = tuple(
        dataclasses.replace(b, color="red" if b.id == red else others[i % 4], rgb=None)
        for i, b in enumerate(scene.blocks)
    )
    return Scene(blocks, scene.name, scene.category), red


def test_headless_demo_picks_the_described_block(model_file, tmp_path, capfd):
    scene, red = _one_red_block_scene(seed=11)
    scene_file = tmp_path / "scene.json"
    scene_file.write_text(json.dumps(scene.to_dict()))
    argv = ["demo", "--headless", "--scene", str(scene_file), "--description", "red"]
    status = main([*argv, "--model", str(model_file), "--json"])
    assert status == 0
    out = capfd.readouterr().out.strip().splitlines()
    assert len(out) == 1  # pybullet's own logs went to stderr
    result = json.loads(out[0])
    assert result["description"] == ["red"]
    assert result["identified"] == red
    assert max(result["probabilities"], key=result["probabilities"].get) == red
    assert set(result["probabilities"]) == set(scene.block_ids)
    assert result["grasped"] == red and result["success"] is True
    assert result["plan"]["arm"] in ("left", "right")
    assert result["plan"]["eq"] < 0.05 and result["plan"]["ineq"] < 0.05
    assert 0 < result["timings"]["to_first_motion_s"] < result["timings"]["total_s"]


@pytest.mark.parametrize(
    ("args", "reason"),
    [
        (["--description", "red"], "--scene"),
        (["--scene", "missing.json", "--description", "red"], "does not exist"),
        (["--scene", "SCENE", "--description", "purple"], "unknown symbol 'purple'"),
        (["--scene", "SCENE", "--description", "  "], "--description"),
        (["--scene", "SCENE", "--description", "red", "--model", "nope.json"], "nope.json"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, reason, model_file, tmp_path, capsys):
    scene_file = tmp_path / "scene.json"
    scene_file.write_text(json.dumps(random_scene(np.random.default_rng(0), 3).to_dict()))
    args = [str(scene_file) if a == "SCENE" else a for a in args]
    if "--model" not in args:
        args += ["--model", str(model_file)]
    assert main(["demo", "--headless", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert reason in err and len(err.splitlines()) == 1


def test_scene_errors_name_the_problem(tmp_path, model_file, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"blocks": [{"id": "a", "color": "red", "size": [1, 1, 1]}]}))
    argv = ["demo", "--headless", "--scene", str(bad), "--description", "red"]
    assert main([*argv, "--model", str(model_file)]) == 2
    assert "block 'a'" in capsys.readouterr().err


def _relational_scene(name: str) -> Scene:
    from sim.descriptions import relational_scene_paths
    from sim.scene import load_scene

    return load_scene(next(p for p in relational_scene_paths() if p.stem == name))


def _run(session, model, text: str):  # type: ignore[no-untyped-def]
    return session.run(text, model, model.lexicon_.parse(text))


def test_a_relational_description_lifts_the_block_it_means(relational_model):
    """r1: four red cubes in a row, a blue one behind; b is the red block left of the blue one."""
    from sim.robot.pipeline import DemoSession

    with DemoSession(_relational_scene("r1")) as session:
        result = _run(session, relational_model, "red left_of blue")
    assert result.description == ("red", "left_of", "blue")
    assert result.identified == "b"
    assert result.grasped == "b" and result.success, result.error


def test_the_top_block_of_a_stack_is_picked_and_its_support_refused(relational_model):
    """r2: yellow b stands on green a. "green" means a, which the robot must not pull out from
    under b; "yellow on green" lifts b off a, and a stays where it was."""
    from sim.robot.pipeline import DemoSession

    with DemoSession(_relational_scene("r2")) as session:
        arm = pr2_arm_angles(session)
        session.look()  # as the live view does when the scene is loaded
        refused = _run(session, relational_model, "green")
        assert refused.perception_reused
        assert refused.identified == "a"
        assert refused.plan is None and refused.grasped is None and not refused.success
        assert refused.blocked_by == ["b"]
        assert refused.error == "the green block a has the yellow block b on it; pick that first"
        assert refused.to_dict()["blocked_by"] == ["b"]
        np.testing.assert_allclose(pr2_arm_angles(session), arm, atol=1e-6)  # it did not move
        support_before = _position(session, "a")
        result = _run(session, relational_model, "yellow on green")
        assert result.identified == "b"
        assert result.grasped == "b" and result.success, result.error
        support_moved = np.linalg.norm(_position(session, "a") - support_before)
        assert support_moved < 0.005, f"the support moved {support_moved * 100:.1f} cm"


def pr2_arm_angles(session) -> np.ndarray:  # type: ignore[no-untyped-def]
    from sim.robot import pr2

    return np.concatenate([session.robot.joint_positions(pr2.arm_joints(s)) for s in pr2.SIDES])


def _position(session, block: str) -> np.ndarray:  # type: ignore[no-untyped-def]
    import pybullet as p

    body = session.bodies[block]
    return np.array(p.getBasePositionAndOrientation(body, physicsClientId=session.client)[0])


def test_a_look_before_the_description_is_reused_only_while_nothing_moves():
    import pybullet as p

    from sim.robot.pipeline import DemoSession

    scene, red = _one_red_block_scene(seed=11)
    with DemoSession(scene) as session:
        looked = session.look()
        observation, reused = session.current_observation()
        assert reused and observation is looked
        again, reused = session.current_observation()  # a look serves one description
        assert not reused and again is not looked
        session.look()
        body = session.bodies[red]
        p.resetBasePositionAndOrientation(
            body, (0.0, -0.05, 0.03), (0, 0, 0, 1), physicsClientId=session.client
        )
        observation, reused = session.current_observation()
        assert not reused and observation is not looked
        moved = observation.objects[observation.object_ids.index(red)].points.mean(axis=0)
        assert np.linalg.norm(moved[:2] - [0.0, -0.05]) < 0.02  # the new frame sees it moved


def test_a_relation_the_model_never_learned_is_refused_with_the_reason(model_file, capsys):
    """The synthetic model was fitted on plain descriptions only."""
    from sim.descriptions import relational_scene_paths

    scene = str(next(p for p in relational_scene_paths() if p.stem == "r1"))
    argv = ["demo", "--headless", "--scene", scene, "--description", "red left_of blue"]
    assert main([*argv, "--model", str(model_file)]) == 2
    err = capsys.readouterr().err.strip()
    assert "has not learned the relation 'left_of'" in err and len(err.splitlines()) == 1
