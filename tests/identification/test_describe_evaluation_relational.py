"""Evaluation of generated descriptions with relations: the relational scenes r1, r3, r5 next to
four paper scenes, the simulated crowd reading relational descriptions.

SYNTHETIC: the identifications come from the simulated crowd (``sim.crowd``), not people.
"""

from __future__ import annotations

import json
import zlib

import numpy as np
import pytest

from backend.cli import main
from backend.identification.dataset import Dataset
from backend.identification.describe import DEFAULT_RELATION_COST
from backend.identification.describe_evaluation import (
    LISTENER_SEED,
    evaluate_descriptions,
    format_describe_table,
    generation_records,
)
from backend.identification.lexicon import load_lexicon
from sim.crowd import (
    annotate_relational,
    crowd_identifications,
    make_crowd,
    paper_scenes,
    relational_crowd_identifications,
    relational_environment,
    relational_scenes,
    scene_view,
)
from sim.descriptions import load_descriptions, load_relational_descriptions
from sim.observe import observe_scene

PAPER = ("e1_1", "e1_2", "e2_1", "e3_1")
RELATIONAL = ("r1", "r3", "r5")


@pytest.fixture(scope="module")
def scenes():
    paper = {n: s for n, s in paper_scenes().items() if n in PAPER}
    relational = {n: s for n, s in relational_scenes().items() if n in RELATIONAL}
    return {**paper, **relational}


@pytest.fixture(scope="module")
def dataset(scenes) -> Dataset:
    """Paper scenes as the head camera sees them, relational ones as the seed data has them,
    with the simulated crowd's answers to their committed descriptions."""
    envs = {}
    for name in PAPER:
        env = observe_scene(scenes[name]).environment
        assert env is not None
        envs[name] = env
    for name in RELATIONAL:
        envs[name] = relational_environment(scenes[name])
    plain = {n: d for n, d in load_descriptions().items() if n in PAPER}
    relational = {n: d for n, d in load_relational_descriptions().items() if n in RELATIONAL}
    paper_scenes_only = {n: scenes[n] for n in PAPER}
    answers = crowd_identifications(paper_scenes_only, plain) + relational_crowd_identifications(
        {n: scenes[n] for n in RELATIONAL}, relational
    )
    return Dataset(envs, answers)


@pytest.fixture(scope="module")
def records(dataset, scenes):
    # Without the extra relation cost the RSA speaker proposes relational descriptions here.
    return generation_records(dataset, scenes, relation_cost=0.0)


def test_the_relational_category_is_evaluated(dataset, records) -> None:
    relational = [r for r in records if r["category"] == 6]
    expected = {(n, o) for n in RELATIONAL for o in dataset.environments[n].object_ids}
    assert {(r["environment"], r["target"]) for r in relational} == expected
    assert all(r["simulated_accuracy"] is not None for r in records)
    assert not any(r["relational"] for r in records if r["method"] == "incremental")


def test_relational_descriptions_are_read_by_the_relational_crowd(records, scenes) -> None:
    lexicon = load_lexicon()
    generated = [r for r in records if r["relational"]]
    assert generated  # the exact generator or RSA proposes some relational descriptions
    crowd = make_crowd()
    for r in generated:
        words = tuple(r["description"].split())
        assert lexicon.parse_description(words).is_relational
        scene = scenes[r["environment"]]
        key = f"{r['environment']}/{r['target']}/{r['description']}"
        selections = [
            annotate_relational(
                a,
                scene,
                words,
                np.random.default_rng([LISTENER_SEED, zlib.crc32(f"{key}/{a.id}".encode())]),
                scene_view(scene),
            )
            for a in crowd
        ]
        credit = np.mean([(r["target"] in s) / len(s) for s in selections])
        assert r["simulated_accuracy"] == pytest.approx(credit)


def test_held_out_relational_identifications_match_by_structure(dataset, records) -> None:
    lexicon = load_lexicon()
    for r in records:
        key = lexicon.parse_description(r["description"]).key()
        same = [
            i
            for i in dataset.identifications
            if i.environment == r["environment"]
            and lexicon.parse_description(i.description).key() == key
        ]
        assert r["data_n"] == len(same)


def test_the_table_reports_category_6_and_the_groups(dataset, scenes) -> None:
    result = evaluate_descriptions(dataset, scenes, protocols=("environment",))
    block = result["generation"]["environment"]
    assert "6" in block["by_category"]
    assert set(block["comparison_by_group"]) == {"all", "paper (1-5)", "relational (6)"}
    assert "6" in result["listeners"]["environment"]["by_category"]
    text = format_describe_table(result)
    assert "γ6" in text and "relational (6): exact vs incremental" in text


def test_the_command_gives_the_relational_scenes_to_the_simulated_listener(
    dataset, tmp_path, capsys
) -> None:
    path = tmp_path / "dataset.json"
    dataset.save(path)
    capsys.readouterr()
    args = ["evaluate", "--data", str(path), "--describe", "--json", "--protocol", "environment"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    records = out["generation"]["environment"]["records"]
    relational = [r for r in records if r["environment"] in RELATIONAL]
    assert relational and all(r["simulated_accuracy"] is not None for r in relational)
    assert out["relation_cost"] == DEFAULT_RELATION_COST
