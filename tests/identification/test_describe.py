"""Description generation: exact search against brute force, ranking rule, Incremental Algorithm."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest

from backend.identification.dataset import Dataset
from backend.identification.describe import (
    TargetError,
    candidate_log_proba,
    candidate_set,
    describe,
    incremental_describe,
    learn_preference_order,
    symbol_extensions,
)
from backend.identification.environment import Environment
from backend.identification.model import IdentificationModel
from backend.identification.synthetic import random_dataset, random_environment


@pytest.fixture(scope="module")
def dataset() -> Dataset:
    """SYNTHETIC: generated environments and simulated annotators."""
    return random_dataset(np.random.default_rng(3), 12, descriptions_per_environment=20)


@pytest.fixture(scope="module")
def model(dataset: Dataset) -> IdentificationModel:
    return IdentificationModel(l2=1e-3).fit(dataset)


@pytest.fixture(scope="module")
def env() -> Environment:
    return random_environment(np.random.default_rng(11), 8, "gen8")


def test_candidate_set_is_every_subset_of_up_to_three_symbols(model) -> None:
    symbols = model.lexicon_.symbols
    candidates = candidate_set(symbols, 3)
    assert len(symbols) == 15 and candidates.size == 15 + 105 + 455 == 575
    sets = {frozenset(candidates.symbols_of(i)) for i in range(candidates.size)}
    expected = {frozenset(c) for k in (1, 2, 3) for c in itertools.combinations(symbols, k)}
    assert sets == expected
    assert np.all(np.diff(candidates.lengths) >= 0)  # fewer symbols first
    np.testing.assert_array_equal(candidates.membership.sum(axis=1), candidates.lengths)


def test_vectorised_probabilities_equal_predict_proba(model, env) -> None:
    candidates = candidate_set(model.lexicon_.symbols, 3)
    log_p = candidate_log_proba(model, env, candidates)
    for i in range(0, candidates.size, 37):
        expected = model.predict_proba(env, candidates.symbols_of(i))
        np.testing.assert_allclose(np.exp(log_p[:, i]), expected, rtol=1e-9, atol=1e-12)


def _brute_force_ranking(model, env, target, max_symbols, threshold):
    """The documented rule, written out with predict_proba and sorted()."""
    t = env.object_ids.index(target)
    rows = []
    for k in range(1, max_symbols + 1):
        for combo in itertools.combinations(model.lexicon_.symbols, k):
            p = model.predict_proba(env, combo)
            single = p[t] > np.delete(p, t).max() and p[t] >= threshold
            key = (0, k, -p[t]) if single else (1, -p[t], k)
            rows.append((key, combo, p[t]))
    rows.sort(key=lambda r: r[0])
    return rows


@pytest.mark.parametrize(("max_symbols", "threshold"), [(3, 0.5), (2, 0.8), (1, 0.5)])
def test_describe_is_the_exact_search_under_the_ranking_rule(
    model, env, max_symbols, threshold
) -> None:
    for target in env.object_ids[:4]:
        found = describe(model, env, target, max_symbols, top_k=6, threshold=threshold)
        expected = _brute_force_ranking(model, env, target, max_symbols, threshold)[:6]
        assert [d.symbols for d in found] == [combo for _, combo, _ in expected]
        np.testing.assert_allclose([d.probability for d in found], [p for *_, p in expected])
        assert all(len(d.symbols) <= max_symbols for d in found)
        assert [d.singles_out for d in found] == [key[0] == 0 for key, _, _ in expected]


def test_singling_out_descriptions_come_first_and_shortest_first(model, env) -> None:
    found = describe(model, env, env.object_ids[0], 3, top_k=575)
    assert len(found) == 575
    flags = [d.singles_out for d in found]
    assert flags == sorted(flags, reverse=True)
    singled = [len(d.symbols) for d in found if d.singles_out]
    assert singled == sorted(singled)


def test_bad_target_and_bounds_are_refused(model, env) -> None:
    with pytest.raises(TargetError, match="gen8"):
        describe(model, env, "nope")
    with pytest.raises(ValueError, match="max_symbols"):
        describe(model, env, env.object_ids[0], max_symbols=0)
    with pytest.raises(ValueError, match="top_k"):
        describe(model, env, env.object_ids[0], top_k=0)


def test_twenty_objects_under_50_ms(model) -> None:
    env = random_environment(np.random.default_rng(5), 20, "gen20")
    describe(model, env, env.object_ids[0])
    times = []
    for k in range(5):
        fresh = Environment(f"g{k}", env.object_ids, env.features.copy(), env.feature_names)
        start = time.perf_counter()
        describe(model, fresh, fresh.object_ids[k])
        times.append(time.perf_counter() - start)
    assert min(times) < 0.05


def test_preference_order_sorts_symbols_by_mean_gain(model, dataset) -> None:
    order = learn_preference_order(model, dataset)
    assert sorted(order) == sorted(model.lexicon_.symbols)
    # The mean gain per symbol, one identification at a time (no grouping).
    gains: dict[str, list[float]] = {s: [] for s in model.lexicon_.symbols}
    for ident in dataset.identifications[::1]:
        env = dataset.environments[ident.environment]
        chosen = np.isin(env.object_ids, ident.selected)
        desc = model.lexicon_.parse(ident.description)
        full = model.predict_proba(env, desc)[chosen].sum()
        for s in desc:
            rest = [x for x in desc if x != s]
            base = model.predict_proba(env, rest)[chosen].sum() if rest else chosen.mean()
            gains[s].append(full - base)
    mean = {s: np.mean(g) if g else -np.inf for s, g in gains.items()}
    values = [mean[s] for s in order]
    assert all(a >= b - 1e-12 for a, b in itertools.pairwise(values))


def test_incremental_algorithm_adds_only_symbols_that_rule_out_distractors(model, dataset, env):
    order = learn_preference_order(model, dataset)
    extension = symbol_extensions(model, env)
    column = {s: i for i, s in enumerate(model.lexicon_.symbols)}
    singled = 0
    for t, target in enumerate(env.object_ids):
        result = incremental_describe(model, env, target, order)
        remaining = np.ones(env.n_objects, bool)
        remaining[t] = False
        for s in result.symbols:
            applies = extension[:, column[s]]
            assert applies[t]  # true of the target
            assert (remaining & ~applies).any() or len(result.symbols) == 1
            remaining &= applies
        assert list(result.symbols) == sorted(result.symbols, key=order.index)
        last = order.index(result.symbols[-1])
        if remaining.any():  # still ambiguous: no later symbol could have ruled anything out
            for s in order[last + 1 :]:
                applies = extension[:, column[s]]
                assert not (applies[t] and (remaining & ~applies).any())
        else:
            singled += 1
        np.testing.assert_allclose(result.probability, model.predict_proba(env, result.symbols)[t])
    assert singled >= env.n_objects // 2
