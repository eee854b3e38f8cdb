"""``deixis identify`` with relational descriptions on stacks, with the default (seed) model.

The subprocess runs on a copy of the session's seed cache with no store, so the model is the one
fitted to the seed data (plain + relational); the scene is rendered and the stacks split by the
block extraction (no ground truth).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from backend.identification.model import IdentificationModel
from sim.seed import load_seed_dataset, seed_subset

ROOT = Path(__file__).resolve().parents[2]
ENTRY = "import sys; from backend.cli import main; sys.exit(main())"
R2 = ROOT / "sim" / "scenes" / "relational" / "r2.json"  # b (yellow) on a (green), e on d (blue)


@pytest.fixture(scope="module")
def data_dir(seed_data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh install's data directory: the seed cache, no store."""
    target = tmp_path_factory.mktemp("identify-relational") / "data"
    shutil.copytree(seed_data_dir, target)
    return target


def _deixis(data_dir: Path, *args: str | Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "DEIXIS_DATA_DIR": str(data_dir), "DEIXIS_SEED_SOURCE": "sim"}
    return subprocess.run(
        [sys.executable, "-c", ENTRY, "identify", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )


@pytest.mark.slow
def test_yellow_on_green_picks_the_block_on_the_green_one(data_dir: Path) -> None:
    result = _deixis(
        data_dir, "--scene", R2, "--description", "yellow on green", "--description", "on blue",
        "--json",
    )
    assert result.returncode == 0, result.stderr
    answers = [json.loads(line) for line in result.stdout.strip().splitlines()]
    assert [a["description"] for a in answers] == [["yellow", "on", "green"], ["on", "blue"]]
    for answer in answers:
        assert sorted(o["id"] for o in answer["objects"]) == list("abcdef")  # stacks split
        assert answer["missed"] == []
        assert answer["model"]["version"].startswith("seed-")
    best = [(a["objects"][0]["id"], a["objects"][0]["probability"]) for a in answers]
    assert best[0][0] == "b" and best[0][1] > 0.5  # the yellow block on the green one
    assert best[1][0] == "e" and best[1][1] > 0.5  # the block on the blue one


@pytest.mark.slow
def test_a_plain_model_refuses_relation_words_in_one_line(data_dir: Path, tmp_path: Path) -> None:
    plain = tmp_path / "plain.json"
    paper = seed_subset(load_seed_dataset(data_dir, progress=False), "paper")
    IdentificationModel().fit(paper).save(plain)
    result = _deixis(data_dir, "--scene", R2, "--description", "yellow on green", "--model", plain)
    assert result.returncode == 2
    assert "unknown symbol 'on'" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_a_relation_without_landmark_words_exits_2(data_dir: Path) -> None:
    result = _deixis(data_dir, "--scene", R2, "--description", "yellow on")
    assert result.returncode == 2
    assert "needs landmark words" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
