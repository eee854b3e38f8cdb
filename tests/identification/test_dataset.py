"""Target distributions and the dataset container."""

from __future__ import annotations

import json

import numpy as np
import pytest

from backend.identification.dataset import (
    TARGET_FLOOR,
    Dataset,
    DatasetError,
    EmptySelectionError,
    Identification,
    target_distribution,
)
from backend.identification.synthetic import random_dataset, random_environment


def test_target_gives_floor_to_unselected_and_rest_uniformly_to_selected() -> None:
    p = target_distribution(["a", "b", "c", "d"], {"b", "d"})
    assert TARGET_FLOOR == 0.005
    np.testing.assert_allclose(p, [0.005, 0.4950, 0.005, 0.4950])
    assert p.sum() == pytest.approx(1.0)


def test_target_single_selection_and_all_selected() -> None:
    np.testing.assert_allclose(target_distribution(["a", "b", "c"], ["c"]), [0.005, 0.005, 0.99])
    np.testing.assert_allclose(target_distribution(["a", "b"], ["a", "b"]), [0.5, 0.5])


def test_target_rejects_empty_and_unknown_selections() -> None:
    with pytest.raises(EmptySelectionError, match="selects no object"):
        target_distribution(["a", "b"], [])
    with pytest.raises(ValueError, match="'z'"):
        target_distribution(["a", "b"], ["a", "z"])


def test_target_rejects_floor_that_leaves_no_mass() -> None:
    with pytest.raises(ValueError, match="smaller floor"):
        target_distribution([str(i) for i in range(300)], ["0"])


def _small_dataset() -> Dataset:
    return random_dataset(np.random.default_rng(1), 4, descriptions_per_environment=3, annotators=2)


def test_dataset_round_trips_through_json(tmp_path) -> None:
    ds = _small_dataset()
    ds.save(tmp_path / "d.json")
    back = Dataset.load(tmp_path / "d.json")
    assert back.identifications == ds.identifications
    assert list(back.environments) == list(ds.environments)
    for name, env in ds.environments.items():
        np.testing.assert_array_equal(back.environments[name].features, env.features)
        assert back.environments[name].category == env.category


def test_dataset_rejects_unknown_environment_and_object() -> None:
    env = random_environment(np.random.default_rng(0), 3, "e")
    with pytest.raises(DatasetError, match="unknown environment 'nope'"):
        Dataset({"e": env}, [Identification("nope", ("left",), ("o0",))])
    with pytest.raises(DatasetError, match="'o9' are not objects of e"):
        Dataset({"e": env}, [Identification("e", ("left",), ("o9",))])
    with pytest.raises(EmptySelectionError):
        Dataset({"e": env}, [Identification("e", ("left",), ())])


def test_dataset_load_reports_bad_files(tmp_path) -> None:
    with pytest.raises(DatasetError, match="does not exist"):
        Dataset.load(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(DatasetError, match="not valid JSON"):
        Dataset.load(tmp_path / "bad.json")
    (tmp_path / "shape.json").write_text(json.dumps({"identifications": []}))
    with pytest.raises(DatasetError, match="environments"):
        Dataset.load(tmp_path / "shape.json")


def test_subset_and_categories() -> None:
    ds = _small_dataset()
    sub = ds.subset(["syn_0", "syn_2"])
    assert set(sub.environments) == {"syn_0", "syn_2"}
    assert {i.environment for i in sub.identifications} == {"syn_0", "syn_2"}
    assert len(sub) == 2 * 3 * 2
    assert sum(len(v) for v in ds.categories().values()) == 4
    with pytest.raises(DatasetError, match="unknown environment"):
        ds.subset(["syn_99"])
