"""The lexicon data files: one or several feature groups per symbol."""

from __future__ import annotations

import numpy as np
import pytest

from backend.identification.dataset import Dataset
from backend.identification.environment import RAW_2D_FEATURES, RAW_3D_FEATURES, Environment
from backend.identification.lexicon import (
    LEXICON_3D_PATH,
    LexiconError,
    lexicon_from_mapping,
    load_lexicon,
)
from backend.identification.model import IdentificationModel
from backend.identification.synthetic import random_dataset


def test_paper_lexicon_has_one_group_per_symbol() -> None:
    lexicon = load_lexicon()
    assert len(lexicon.symbols) == 15
    assert lexicon.groups_of("left") == ("horizontal",)
    assert lexicon.groups_of("white") == ("lightness",)


def test_several_groups_per_symbol_and_clear_errors() -> None:
    lexicon = load_lexicon(LEXICON_3D_PATH)
    assert lexicon.group("tall") == "shape"  # the primary group stays a string
    assert lexicon.groups_of("tall") == ("shape", "height_3d")
    assert lexicon.to_dict()["tall"] == ["shape", "height_3d"] and lexicon.to_dict()["red"] == "hue"
    assert lexicon_from_mapping(lexicon.to_dict()) == lexicon
    with pytest.raises(LexiconError, match="'nope'"):
        lexicon_from_mapping({"tall": ["shape", "nope"]})
    with pytest.raises(LexiconError, match="distinct"):
        lexicon_from_mapping({"tall": ["shape", "shape"]})


def _with_3d(env: Environment, rng: np.random.Generator) -> Environment:
    height = env.column("height") * 0.5 + rng.uniform(0, 0.01, env.n_objects)
    extra = np.column_stack(
        [
            height,
            env.column("width"),
            env.column("width") * 0.6,
            env.column("area") * height,
            env.column("x"),
            env.column("y"),
            height / 2,
        ]
    )
    return Environment(
        env.name,
        env.object_ids,
        np.hstack([env.features, extra]),
        RAW_2D_FEATURES + RAW_3D_FEATURES,
        env.category,
    )


def test_a_3d_lexicon_model_uses_both_groups_and_round_trips(tmp_path) -> None:
    rng = np.random.default_rng(4)
    base = random_dataset(rng, 6, descriptions_per_environment=6, annotators=3)
    envs = {n: _with_3d(e, rng) for n, e in base.environments.items()}
    dataset = Dataset(envs, base.identifications)
    model = IdentificationModel(lexicon=load_lexicon(LEXICON_3D_PATH)).fit(dataset)
    assert [m["group"] for m in model.layout_.feature_maps()["tall"]] == ["shape"] * 3 + [
        "height_3d"
    ]
    model.save(tmp_path / "m.json")
    loaded = IdentificationModel.load(tmp_path / "m.json")
    env = envs["syn_0"]
    np.testing.assert_array_equal(
        loaded.predict_proba(env, "tall"), model.predict_proba(env, "tall")
    )
    flat = base.environments["syn_0"]  # 2D only: the 3D groups cannot be computed
    with pytest.raises(ValueError, match="height_3d"):
        model.predict_proba(flat, "tall")
