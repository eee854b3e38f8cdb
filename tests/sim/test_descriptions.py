"""Descriptions of the paper environments: counts, validity, ground truth and the committed file."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from backend.identification.lexicon import load_lexicon
from sim.descriptions import (
    DESCRIPTIONS_PATH,
    SYMBOLS,
    description_scores,
    descriptions_text,
    generate_all,
    generate_descriptions,
    load_descriptions,
    symbol_degrees,
)
from sim.scene import load_scene, paper_scene_paths, parse_scene


@pytest.fixture(scope="module")
def committed():
    return load_descriptions()


@pytest.fixture(scope="module")
def scenes():
    return {p.stem: load_scene(p) for p in paper_scene_paths()}


def _row_scene() -> dict:
    """Three cubes in a row, left to right: red, green, blue, the blue one twice as tall."""
    def cube(i, colour, x, h=0.05):
        return {"id": i, "color": colour, "size": [0.05, 0.05, h], "position": [x, 0.0]}

    return {"name": "row", "blocks": [cube("a", "red", -0.15), cube("b", "green", 0.0),
                                       cube("c", "blue", 0.15, 0.10)]}


def test_660_descriptions_about_30_per_environment(committed) -> None:
    assert sum(len(v) for v in committed.values()) == 660
    assert sorted(committed) == sorted(p.stem for p in paper_scene_paths())
    for descriptions in committed.values():
        assert 25 <= len(descriptions) <= 40
        assert len({d.id for d in descriptions}) == len(descriptions)
        assert len({d.symbols for d in descriptions}) == len(descriptions), "all different"


def test_every_description_uses_lexicon_symbols_and_names_a_real_block(committed, scenes) -> None:
    lexicon = load_lexicon()
    for name, descriptions in committed.items():
        for d in descriptions:
            assert lexicon.parse(list(d.symbols)) == d.symbols
            assert d.intended in scenes[name].block_ids


def test_each_object_is_described_several_times(committed, scenes) -> None:
    for name, descriptions in committed.items():
        counts = Counter(d.intended for d in descriptions)
        assert set(counts) == set(scenes[name].block_ids), name
        assert min(counts.values()) >= 2, name


def test_descriptions_range_from_one_word_to_over_specific(committed) -> None:
    lengths = Counter(len(d.symbols) for ds in committed.values() for d in ds)
    assert lengths[1] > 50 and lengths[2] > 50 and lengths[3] + lengths[4] > 30


def test_intended_block_fits_its_description_best(committed, scenes) -> None:
    """The writer's block is always among the best-fitting blocks under the ground truth."""
    ambiguous = 0
    for name, descriptions in committed.items():
        degrees = symbol_degrees(scenes[name])
        for d in descriptions:
            scores = description_scores(degrees, d.symbols)
            intended = scenes[name].block_ids.index(d.intended)
            assert scores[intended] >= 0.5 * scores.max(), (name, d)
            ambiguous += int(np.sum(scores >= 0.5 * scores.max()) > 1)
    assert 60 < ambiguous < 400, "some but not most descriptions are ambiguous"


def test_committed_file_equals_the_generator_output() -> None:
    assert DESCRIPTIONS_PATH.read_text(encoding="utf-8") == descriptions_text(generate_all())
    data = json.loads(DESCRIPTIONS_PATH.read_text(encoding="utf-8"))
    assert data["synthetic"] is True


def test_ground_truth_reads_position_height_and_colour() -> None:
    scene = parse_scene(_row_scene())
    degrees = symbol_degrees(scene)
    row = {s: degrees[SYMBOLS.index(s)] for s in ("left", "right", "tall", "green", "yellow")}
    assert np.argmax(row["left"]) == 0 and np.argmax(row["right"]) == 2
    assert np.argmax(row["tall"]) == 2 and row["tall"][0] < 0.5
    assert row["green"][1] == 1.0 and row["green"][0] < 0.05
    assert row["yellow"].max() < 0.05, "no block is yellow"


def test_generation_is_seeded() -> None:
    scene = parse_scene(_row_scene())
    first = generate_descriptions(scene, seed=1, count=12)
    assert first == generate_descriptions(scene, seed=1, count=12)
    assert first != generate_descriptions(scene, seed=2, count=12)
    assert len(first) == 12 and Counter(d.intended for d in first) == {"a": 4, "b": 4, "c": 4}
