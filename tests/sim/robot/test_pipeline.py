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
