"""``deixis describe`` end to end in a subprocess: JSON, the table, the methods, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from backend.identification.describe import describe
from backend.identification.model import IdentificationModel
from backend.identification.synthetic import random_dataset
from sim.generate import random_scene
from sim.observe import observe_scene

ROOT = Path(__file__).resolve().parents[2]
ENTRY = "import sys; from backend.cli import main; sys.exit(main())"


@pytest.fixture(scope="module")
def dataset_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """SYNTHETIC: generated environments and simulated annotators."""
    path = tmp_path_factory.mktemp("data") / "dataset.json"
    random_dataset(np.random.default_rng(0), 20, 10, 5).save(path)
    return path


@pytest.fixture(scope="module")
def model_file(dataset_file: Path) -> Path:
    """A model fitted on the synthetic dataset, saved as JSON."""
    from backend.identification.dataset import Dataset

    path = dataset_file.with_name("model.json")
    IdentificationModel(l2=1e-3).fit(Dataset.load(dataset_file)).save(path)
    return path


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A generated five-block scene."""
    path = tmp_path_factory.mktemp("scene") / "gen.json"
    scene = random_scene(np.random.default_rng(1), 5, name="gen")
    path.write_text(json.dumps(scene.to_dict()), encoding="utf-8")
    return path


def _deixis(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", ENTRY, "describe", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_json_lists_the_exact_search_best_first(model_file: Path, scene_file: Path) -> None:
    result = _deixis(
        "--scene", scene_file, "--target", "c", "--model", model_file, "--json", "--top", "4"
    )
    assert result.returncode == 0, result.stderr
    answer = json.loads(result.stdout)
    assert answer["target"] == "c" and answer["method"] == "exact"
    assert answer["model_version"] == IdentificationModel.load(model_file).version_
    # The same search run in-process on the same camera view gives the same answer.
    from sim.scene import load_scene

    env = observe_scene(load_scene(scene_file)).environment
    expected = describe(IdentificationModel.load(model_file), env, "c", top_k=4)
    assert [d["description"] for d in answer["descriptions"]] == [e.text for e in expected]
    assert [d["probability"] for d in answer["descriptions"]] == pytest.approx(
        [e.probability for e in expected], abs=1e-6
    )


@pytest.mark.parametrize("method", ["rsa", "incremental"])
def test_other_methods_and_the_table(
    model_file: Path, scene_file: Path, dataset_file: Path, method: str
) -> None:
    args = ["--scene", scene_file, "--target", "a", "--model", model_file, "--method", method]
    result = _deixis(*args, "--max-symbols", "2", "--data", dataset_file)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == "target: a" and "missed by extraction" in lines[-1]
    descriptions = lines[1:-1]
    assert len(descriptions) == (5 if method == "rsa" else 1)
    if method == "rsa":  # --max-symbols bounds the search
        assert all(len(line.split()) - 1 <= 2 for line in descriptions if "(" not in line)


@pytest.mark.parametrize(
    ("args", "reason"),
    [
        (["--target", "zz"], "not a block the camera sees"),
        (["--target", "a", "--max-symbols", "0"], "--max-symbols must be 1 to 4"),
        (["--target", "a", "--top", "0"], "--top must be 1 to 100"),
    ],
)
def test_bad_input_exits_2_with_one_line(
    model_file: Path, scene_file: Path, args: list[str], reason: str
) -> None:
    result = _deixis("--scene", scene_file, "--model", model_file, *args)
    assert result.returncode == 2
    assert reason in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_bad_scene_exits_2(model_file: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json", encoding="utf-8")
    result = _deixis("--scene", bad, "--target", "a", "--model", model_file)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
