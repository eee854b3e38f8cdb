"""``deixis identify`` end to end in a subprocess: JSON lines, the table, the image, bad input."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from backend.identification.model import IdentificationModel
from backend.identification.synthetic import random_dataset
from sim.generate import random_scene

ROOT = Path(__file__).resolve().parents[2]
ENTRY = "import sys; from backend.cli import main; sys.exit(main())"


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """SYNTHETIC: a model fitted on simulated annotators (no human data), saved as JSON."""
    path = tmp_path_factory.mktemp("model") / "model.json"
    IdentificationModel(l2=1e-3).fit(random_dataset(np.random.default_rng(0), 20, 10, 5)).save(path)
    return path


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A generated five-block scene."""
    path = tmp_path_factory.mktemp("scene") / "gen.json"
    scene = random_scene(np.random.default_rng(1), 5, name="gen")
    path.write_text(json.dumps(scene.to_dict()), encoding="utf-8")
    return path


def _deixis(
    *args: str | Path, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        # Not `-m backend.cli`: run as __main__, the module's CommandError is a different class.
        [sys.executable, "-c", ENTRY, "identify", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )


def test_json_lines_one_per_description(
    model_file: Path, scene_file: Path, tmp_path: Path, test_output_dir: Path
) -> None:
    image = tmp_path / "out.png"
    result = _deixis(
        "--scene",
        scene_file,
        "--description",
        "green left",
        "--description",
        "tall",
        "--json",
        "--model",
        model_file,
        "--image",
        image,
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 2  # nothing else on stdout (no pybullet banner)
    answers = [json.loads(line) for line in lines]
    assert [a["description"] for a in answers] == [["green", "left"], ["tall"]]
    version = IdentificationModel.load(model_file).version_
    for answer in answers:
        ids = [o["id"] for o in answer["objects"]]
        assert sorted(ids) == ["a", "b", "c", "d", "e"]
        probabilities = [o["probability"] for o in answer["objects"]]
        assert sum(probabilities) == pytest.approx(1.0, abs=1e-5)
        assert probabilities == sorted(probabilities, reverse=True)
        assert answer["missed"] == []
        assert answer["model"] == {"version": version}
    assert answers[0]["objects"] != answers[1]["objects"]
    assert image.exists() and (tmp_path / "out-2.png").exists()
    assert image.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    shutil.copy(image, test_output_dir / "identify_green_left.png")  # for a person to look at


def test_readable_table(model_file: Path, scene_file: Path) -> None:
    result = _deixis("--scene", scene_file, "--description", "red", "--model", model_file)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("description: red")
    assert "missed by extraction: none" in result.stdout


@pytest.mark.parametrize(
    ("args", "reason"),
    [
        (["--description", "gren"], "unknown symbol 'gren'"),
        (["--description", "red", "--scene", "nope.json"], "does not exist"),
        (["--description", "red", "--model", "nope.json"], "does not exist"),
        (["--description", "red", "--image", "/no/such/dir/out.png"], "does not exist"),
        (["--description", "red", "--image", "out.jpg"], "must name a .png"),
    ],
)
def test_bad_input_exits_2_with_one_line(
    model_file: Path, scene_file: Path, args: list[str], reason: str
) -> None:
    base = ["--scene", str(scene_file), "--model", str(model_file)]
    result = _deixis(*base, *args)
    assert result.returncode == 2
    assert reason in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_invalid_scene_exits_2(model_file: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps(
            {
                "blocks": [
                    {"id": "a", "color": "red", "size": [0.05, 0.05, 0.05], "position": [0.5, 0.0]}
                ]
            }
        ),
        encoding="utf-8",
    )
    result = _deixis("--scene", bad, "--description", "red", "--model", model_file)
    assert result.returncode == 2
    assert "block 'a'" in result.stderr and "outside the workspace" in result.stderr


def test_without_a_model_file_or_seed_the_store_must_have_one(
    scene_file: Path, tmp_path: Path
) -> None:
    # With the simulator as seed source (the default) the seed model stands in
    # (tests/services/test_models.py); without one, the store must hold a model.
    env = {
        **os.environ,
        "DEIXIS_DATA_DIR": str(tmp_path / "empty-store"),
        "DEIXIS_SEED_SOURCE": "none",
    }
    result = _deixis("--scene", scene_file, "--description", "red", env=env)
    assert result.returncode == 2
    assert "no active model" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
