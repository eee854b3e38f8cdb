"""RSA speaker and pragmatic listener: normalisation, brute force, the classic implicature,
and the side-by-side cross-validation against ``evaluation.cross_validate``."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from backend.identification.dataset import Dataset
from backend.identification.evaluation import cross_validate
from backend.identification.model import IdentificationModel
from backend.identification.pragmatics import (
    cross_validate_listeners,
    pragmatic_log_proba,
    pragmatic_proba,
    rsa_describe,
    speaker_log_proba,
)
from backend.identification.synthetic import random_dataset, random_environment


@pytest.fixture(scope="module")
def dataset() -> Dataset:
    """SYNTHETIC: generated environments and simulated annotators."""
    return random_dataset(
        np.random.default_rng(4), 8, descriptions_per_environment=12, annotators=4
    )


@pytest.fixture(scope="module")
def model(dataset: Dataset) -> IdentificationModel:
    return IdentificationModel(l2=1e-3).fit(dataset)


def test_scalar_implicature_of_the_classic_reference_game() -> None:
    # Two faces: one wears a hat; the other a hat and glasses. "hat" is literally ambiguous,
    # but a speaker meaning the second face would have said "glasses": L1 reads "hat" as face 0.
    l0 = np.array([[0.5, 1e-9], [0.5, 1.0 - 1e-9]])  # objects x descriptions (hat, glasses)
    log_s1 = speaker_log_proba(np.log(l0), np.array([1, 1]), alpha=1.0, cost=0.0)
    np.testing.assert_allclose(np.exp(log_s1).sum(axis=1), 1.0)
    l1 = np.exp(pragmatic_log_proba(log_s1))
    np.testing.assert_allclose(l1.sum(axis=0), 1.0)
    assert l1[0, 0] == pytest.approx(0.75, abs=1e-6)  # S1(hat|0)=1, S1(hat|1)=1/3
    assert l1[1, 1] > 0.999


def test_alpha_and_cost_are_validated() -> None:
    with pytest.raises(ValueError, match="alpha"):
        speaker_log_proba(np.zeros((2, 2)), np.ones(2), alpha=0.0)
    with pytest.raises(ValueError, match="cost"):
        speaker_log_proba(np.zeros((2, 2)), np.ones(2), cost=-1.0)


def _brute_force_l1(model, env, description, alpha, cost, extra):
    """L1 by loops over predict_proba; ``extra`` joins the alternatives when not among them."""
    alternatives = [c for k in (1, 2, 3) for c in itertools.combinations(model.lexicon_.symbols, k)]
    if extra:
        alternatives.append(tuple(description))
    l0 = np.array([model.predict_proba(env, c) for c in alternatives]).T
    lengths = np.array([len(c) for c in alternatives])
    utility = np.exp(alpha * (np.log(l0) - cost * lengths))
    s1 = utility / utility.sum(axis=1, keepdims=True)
    mine = next(i for i, c in enumerate(alternatives) if set(c) == set(description))
    return s1[:, mine] / s1[:, mine].sum()


@pytest.mark.parametrize(
    ("description", "alpha", "cost"),
    [
        (("red", "left"), 1.0, 0.1),
        (("big",), 2.0, 0.5),
        (("red", "left", "tall", "wide"), 1.5, 0.2),
    ],
)
def test_pragmatic_listener_equals_brute_force(model, description, alpha, cost) -> None:
    env = random_environment(np.random.default_rng(9), 6, "gen6")
    expected = _brute_force_l1(model, env, description, alpha, cost, extra=len(description) > 3)
    np.testing.assert_allclose(pragmatic_proba(model, env, description, alpha, cost), expected)


def test_rsa_speaker_ranks_by_s1_of_the_target(model) -> None:
    env = random_environment(np.random.default_rng(10), 5, "gen5")
    target = env.object_ids[2]
    found = rsa_describe(model, env, target, max_symbols=2, top_k=4, alpha=2.0, cost=0.3)
    alternatives = [c for k in (1, 2) for c in itertools.combinations(model.lexicon_.symbols, k)]
    utility = [2.0 * (np.log(model.predict_proba(env, c)[2]) - 0.3 * len(c)) for c in alternatives]
    best = [alternatives[i] for i in np.argsort(-np.array(utility), kind="stable")[:4]]
    assert [d.symbols for d in found] == best
    for d in found:
        assert d.probability == pytest.approx(model.predict_proba(env, d.symbols)[2])


@pytest.mark.parametrize("protocol", ["environment", "category"])
def test_literal_column_reproduces_cross_validate_on_the_same_folds(dataset, protocol) -> None:
    side_by_side = cross_validate_listeners(dataset, protocol, IdentificationModel(l2=1e-3))
    reference = cross_validate(dataset, protocol, IdentificationModel(l2=1e-3)).average
    assert side_by_side["n_identifications"] == reference["n_identifications"]
    for metric in ("t_lklh", "kl", "top1"):
        assert side_by_side["literal"][metric] == pytest.approx(reference[metric], rel=1e-6)
    pragmatic = side_by_side["pragmatic"]
    assert 0 < pragmatic["t_lklh"] < 1 and pragmatic["kl"] > 0 and 0 <= pragmatic["top1"] <= 1
    assert pragmatic != side_by_side["literal"]
