"""The simulated crowd: reproducible, labelled synthetic, never empty, human-like agreement."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from sim.crowd import (
    N_ANNOTATORS,
    Annotator,
    agreement_summary,
    annotate,
    crowd_identifications,
    make_crowd,
    paper_scenes,
)
from sim.descriptions import Interpretation, load_descriptions
from sim.scene import parse_scene


@pytest.fixture(scope="module")
def scenes():
    return paper_scenes()


@pytest.fixture(scope="module")
def descriptions():
    return load_descriptions()


@pytest.fixture(scope="module")
def answers(scenes, descriptions):
    return crowd_identifications(scenes, descriptions)


def _few(descriptions, names=("e1_1", "e2_2", "e4_1")):
    return {n: descriptions[n] for n in names}


def test_ten_annotators_give_6600_synthetic_identifications(answers) -> None:
    assert len(answers) == 6600
    assert all(a.synthetic for a in answers)
    assert Counter(a.annotator for a in answers) == {f"sim-{i:02d}": 660 for i in range(1, 11)}
    assert all(a.selected for a in answers), "no identification is empty"


def test_selected_ids_are_blocks_of_the_scene(answers, scenes) -> None:
    for a in answers:
        assert set(a.selected) <= set(scenes[a.environment].block_ids)
        assert len(set(a.selected)) == len(a.selected)


def test_same_seed_same_answers_other_seed_other_answers(scenes, descriptions) -> None:
    few = _few(descriptions)
    first = crowd_identifications(scenes, few, seed=3)
    assert first == crowd_identifications(scenes, few, seed=3)
    other = crowd_identifications(scenes, few, seed=4)
    assert len(other) == len(first)
    assert sum(a.selected != b.selected for a, b in zip(first, other, strict=True)) > 10


def test_annotators_differ_in_their_readings() -> None:
    crowd = make_crowd()
    assert len(crowd) == N_ANNOTATORS
    assert len({a.reading.position_threshold for a in crowd}) == N_ANNOTATORS
    assert len({a.selection_ratio for a in crowd}) == N_ANNOTATORS
    assert make_crowd(seed=1) != make_crowd(seed=2)


def test_clear_colour_descriptions_in_category_1_are_answered_alike(answers, descriptions) -> None:
    """On one-colour-word descriptions in category 1 most annotators pick just the intended one."""
    intended = {(n, d.symbols): d.intended for n, ds in descriptions.items() for d in ds}
    colour_words = {"red", "green", "blue", "yellow", "white"}
    hits = [
        a.selected == (intended[(a.environment, a.description)],)
        for a in answers
        if a.environment.startswith("e1_")
        and len(a.description) == 1
        and a.description[0] in colour_words
    ]
    assert len(hits) > 100
    assert np.mean(hits) > 0.85


def test_ambiguous_descriptions_split_the_crowd(answers, scenes) -> None:
    """A lone colour word where several blocks have that colour: most select several blocks."""

    def shared_colour(a) -> bool:
        word = a.description[0]
        return sum(b.color == word for b in scenes[a.environment].blocks) >= 2

    ambiguous = [
        a
        for a in answers
        if len(a.description) == 1
        and a.description[0] in {"red", "green", "blue", "yellow", "white"}
        and shared_colour(a)
    ]
    assert len(ambiguous) >= 30
    assert np.mean([len(a.selected) > 1 for a in ambiguous]) > 0.5
    assert len({(a.environment, a.selected) for a in ambiguous}) > len(ambiguous) // 10


def test_thresholds_decide_how_far_left_counts_as_left() -> None:
    row = parse_scene(
        {
            "blocks": [
                {"id": k, "color": "red", "size": [0.05, 0.05, 0.05], "position": [x, 0.0]}
                for k, x in zip("abcde", (-0.2, -0.1, 0.0, 0.1, 0.2), strict=True)
            ]
        }
    )

    def person(threshold: float) -> Annotator:
        return Annotator(
            "sim-x", Interpretation(position_threshold=threshold), 0.0, 0.5, 0.0, 0.0, 0.0, 0.0
        )

    rng = np.random.default_rng(0)
    assert annotate(person(0.1), row, ["left"], rng) == ("a",)
    assert annotate(person(0.45), row, ["left"], rng) == ("a", "b")


def test_wood_is_yellow_only_to_tolerant_annotators() -> None:
    scene = parse_scene(
        {
            "blocks": [
                {"id": "w", "color": "wood", "size": [0.05, 0.05, 0.05], "position": [-0.1, 0.0]},
                {"id": "y", "color": "yellow", "size": [0.05, 0.05, 0.05], "position": [0.1, 0.0]},
            ]
        }
    )

    def person(tolerance: float) -> Annotator:
        return Annotator(
            "sim-x", Interpretation(colour_tolerance=tolerance), 0.0, 0.6, 0.0, 0.0, 0.0, 0.0
        )

    rng = np.random.default_rng(0)
    assert annotate(person(0.0), scene, ["yellow"], rng) == ("y",)
    assert annotate(person(1.0), scene, ["yellow"], rng) == ("w", "y")
    assert annotate(person(0.0), scene, ["left", "yellow"], rng) == ("y",)


def test_unknown_symbols_are_rejected() -> None:
    scene = parse_scene(
        {"blocks": [{"id": "a", "color": "red", "size": [0.05] * 3, "position": [0, 0]}]}
    )
    with pytest.raises(ValueError, match="does not know"):
        annotate(make_crowd(1)[0], scene, ["round"], np.random.default_rng(0))


def test_agreement_is_highest_on_simple_scenes_and_lowest_on_crowded_ones(
    answers, descriptions
) -> None:
    summary = agreement_summary(answers, descriptions)
    assert sorted(summary) == [1, 2, 3, 4, 5]
    assert summary[1]["modal_agreement"] > summary[5]["modal_agreement"]
    assert summary[1]["mean_selected"] < summary[5]["mean_selected"]
    assert all(0.8 < s["intended_selected"] <= 1.0 for s in summary.values())


def test_a_bar_pointing_away_looks_tall_only_to_those_who_trust_the_image() -> None:
    """A 12 cm bar lying along the view against a 6 cm cube: 'tall' by reality is the cube."""
    scene = parse_scene(
        {
            "blocks": [
                {"id": "bar", "color": "red", "size": [0.04, 0.12, 0.04], "position": [-0.1, 0.0]},
                {"id": "cube", "color": "red", "size": [0.06, 0.06, 0.06], "position": [0.1, 0.0]},
            ]
        }
    )

    def person(reliance: float) -> Annotator:
        return Annotator(
            "sim-x", Interpretation(image_reliance=reliance), 0.0, 0.9, 0.0, 0.0, 0.0, 0.0
        )

    rng = np.random.default_rng(0)
    assert annotate(person(0.0), scene, ["tall"], rng) == ("cube",)
    assert annotate(person(1.0), scene, ["tall"], rng) == ("bar",)
