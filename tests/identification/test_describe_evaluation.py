"""Evaluation of generated descriptions on three rendered paper scenes and their simulated crowd.

SYNTHETIC: the identifications come from the simulated crowd (``sim.crowd``), not people.
"""

from __future__ import annotations

import json

import pytest

from backend.cli import main
from backend.identification.dataset import Dataset
from backend.identification.describe_evaluation import (
    METHODS,
    evaluate_descriptions,
    format_describe_table,
    generation_records,
    summarise,
)
from sim.crowd import crowd_identifications, paper_scenes
from sim.descriptions import load_descriptions
from sim.observe import observe_scene

NAMES = ("e1_1", "e1_2", "e2_1", "e3_1")


@pytest.fixture(scope="module")
def scenes():
    return {n: s for n, s in paper_scenes().items() if n in NAMES}


@pytest.fixture(scope="module")
def dataset(scenes) -> Dataset:
    """The scenes as the head camera sees them, with the simulated crowd's answers."""
    envs = {}
    for name, scene in scenes.items():
        env = observe_scene(scene).environment
        assert env is not None
        envs[name] = env
    descriptions = {n: d for n, d in load_descriptions().items() if n in NAMES}
    return Dataset(envs, crowd_identifications(scenes, descriptions))


@pytest.fixture(scope="module")
def records(dataset, scenes):
    return generation_records(dataset, scenes)


def test_every_object_is_described_by_every_method(dataset, records) -> None:
    expected = {
        (n, o, m) for n, e in dataset.environments.items() for o in e.object_ids for m in METHODS
    }
    assert {(r["environment"], r["target"], r["method"]) for r in records} == expected
    for r in records:
        assert 1 <= r["length"] <= (3 if r["method"] != "incremental" else 15)
        assert 0.0 <= r["simulated_accuracy"] <= 1.0
        assert r["simulated_exact"] <= r["simulated_accuracy"] + 1e-12


def test_data_listener_uses_the_held_out_identifications_of_that_description(
    dataset, records
) -> None:
    matched = [r for r in records if r["data_n"] > 0]
    assert matched  # some generated descriptions are among the crowd's
    for r in matched:
        same = [
            i
            for i in dataset.identifications
            if i.environment == r["environment"]
            and set(i.description) == set(r["description"].split())
        ]
        assert len(same) == r["data_n"]
        credit = sum((r["target"] in i.selected) / len(i.selected) for i in same) / len(same)
        assert r["data_accuracy"] == pytest.approx(credit)


def test_generated_descriptions_mostly_reach_the_simulated_listener(records) -> None:
    summary = summarise(records)
    # A description the held-out model chose so that it singles the target out should mostly
    # be understood by the crowd; an ambiguous one would score about 1/3 on these scenes.
    assert summary["exact"]["simulated_accuracy"] > 0.6
    assert summary["rsa"]["simulated_accuracy"] > 0.6


def test_same_inputs_give_the_same_evaluation(dataset, scenes, records) -> None:
    assert generation_records(dataset, scenes) == records


def test_table_and_cli(dataset, scenes, tmp_path, capsys) -> None:
    result = evaluate_descriptions(dataset, scenes, protocols=("environment",))
    text = format_describe_table(result)
    for method in METHODS:
        assert method in text
    assert "data (synthetic)" in text and "pragmatic" in text
    path = tmp_path / "dataset.json"
    dataset.save(path)
    capsys.readouterr()
    code = main(["evaluate", "--data", str(path), "--describe", "--json", "--protocol", "category"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["generation"]) == {"category"} and set(out["listeners"]) == {"category"}
    assert out["synthetic_identifications"] is True
    summary = out["generation"]["category"]["summary"]
    assert set(summary) == set(METHODS)
    by_category = out["generation"]["category"]["by_category"]
    categories = {str(e.category) for e in dataset.environments.values()}
    assert set(by_category) == categories
    targets = sum(s["exact"]["targets"] for s in by_category.values())
    assert targets == summary["exact"]["targets"]
