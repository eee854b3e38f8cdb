"""RSA speaker and pragmatic listener with relational alternatives, against brute force.

SYNTHETIC: the model is trained on generated environments and simulated annotators
(``random_relational_dataset``); the row scene is built by hand.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from backend.identification.dataset import Dataset
from backend.identification.describe import (
    candidate_pool,
    candidate_set,
    describe,
    listener_log_proba,
    relational_candidates,
    relational_describe,
    singles_out,
)
from backend.identification.environment import RAW_2D_FEATURES, Environment
from backend.identification.evaluation import cross_validate
from backend.identification.lexicon import load_lexicon
from backend.identification.model import IdentificationModel
from backend.identification.pragmatics import (
    cross_validate_listeners,
    pragmatic_log_proba,
    pragmatic_proba,
    pragmatic_proba_many,
    rsa_describe,
    speaker_log_proba,
)
from backend.identification.synthetic import (
    COLOR_APPEARANCE,
    random_environment,
    random_relational_dataset,
)


@pytest.fixture(scope="module")
def dataset() -> Dataset:
    return random_relational_dataset(np.random.default_rng(3), 30)


@pytest.fixture(scope="module")
def model(dataset: Dataset) -> IdentificationModel:
    return IdentificationModel().fit(dataset)


@pytest.fixture(scope="module")
def plain_model(dataset: Dataset) -> IdentificationModel:
    """The same data without its relational identifications: a model without relations."""
    relations = set(load_lexicon().relations)
    plain = [i for i in dataset.identifications if not relations & set(i.description)]
    assert 0 < len(plain) < len(dataset.identifications)
    return IdentificationModel().fit(Dataset(dataset.environments, plain))


def _paint(features: np.ndarray, rows: list[int], colour: str) -> None:
    col = {c: i for i, c in enumerate(RAW_2D_FEATURES)}
    hue, strength, lightness = COLOR_APPEARANCE[colour]
    features[rows, col["hue"]] = np.radians(hue)
    features[rows, col["hue_strength"]] = strength
    features[rows, col["lightness"]] = lightness


@pytest.fixture(scope="module")
def row() -> Environment:
    """Four equal red blocks in a row (o0-o3) and a blue one (o4) behind the second: the two
    middle blocks have no plain description, only their place relative to the others."""
    env = random_environment(np.random.default_rng(0), 5, "row", colors=("red",))
    features = env.features.copy()
    col = {c: i for i, c in enumerate(RAW_2D_FEATURES)}
    features[:, col["x"]] = [0.2, 0.4, 0.6, 0.8, 0.4]
    features[:, col["y"]] = [0.6, 0.6, 0.6, 0.6, 0.35]
    features[:, col["width"]] = features[:, col["height"]] = 0.08
    features[:, col["area"]] = 0.08 * 0.08 * 0.9
    _paint(features, [0, 1, 2, 3], "red")
    _paint(features, [4], "blue")
    return Environment("row", env.object_ids, features)


def _relational_alternatives(model, env, max_words=3, threshold=0.5):
    """Every [referent] relation landmark description, by loops: its words, P(o | landmark)."""
    symbols = model.lexicon_.symbols
    out = []
    for relation in model.relation_coef_:
        for referent in [(), *((s,) for s in symbols)]:
            for k in (1, 2):
                for landmark in itertools.combinations(symbols, k):
                    if len(referent) + 1 + k > max_words:
                        continue
                    p_lm = model.predict_proba(env, landmark)
                    if p_lm.max() >= threshold:
                        out.append(((*referent, relation, *landmark), p_lm))
    return out


def _brute_force_speaker(model, env, alpha, cost, relation_cost, extra=None):
    """Alternatives (plain, relational, then ``extra``) and log S1 (objects x alternatives)."""
    plain = [
        (c, None) for k in (1, 2, 3) for c in itertools.combinations(model.lexicon_.symbols, k)
    ]
    alternatives = plain + _relational_alternatives(model, env) + ([extra] if extra else [])
    log_l0 = np.log(np.array([model.predict_proba(env, words) for words, _ in alternatives]).T)
    for j, (_, p_landmark) in enumerate(alternatives):
        if p_landmark is not None:  # discounted by the chance the landmark is the referent
            log_l0[:, j] += np.log(np.maximum(1.0 - p_landmark, 1e-12)) - relation_cost
    lengths = np.array([len(words) for words, _ in alternatives])
    return alternatives, speaker_log_proba(log_l0, lengths, alpha, cost)


def test_relational_candidates_are_every_description_with_a_definite_landmark(model, row):
    candidates = relational_candidates(model, row)
    expected = _relational_alternatives(model, row)
    assert [candidates.symbols_of(i) for i in range(candidates.size)] == [w for w, _ in expected]
    np.testing.assert_allclose(candidates.landmark_proba, np.array([p for _, p in expected]).T)
    np.testing.assert_array_equal(candidates.lengths, [len(w) for w, _ in expected])
    for i in range(0, candidates.size, 23):
        p = model.predict_proba(row, candidates.symbols_of(i))
        np.testing.assert_allclose(np.exp(candidates.log_proba[:, i]), p, rtol=1e-9, atol=1e-12)


def test_the_pool_is_the_plain_then_the_relational_candidates(model, plain_model, row):
    pool = candidate_pool(model, row)
    relational = relational_candidates(model, row)
    plain = candidate_set(model.lexicon_.symbols, 3)
    assert pool.size == plain.size + relational.size and relational.size > 0
    assert pool.symbols_of(0) == plain.symbols_of(0)
    assert pool.symbols_of(plain.size) == relational.symbols_of(0)
    np.testing.assert_array_equal(pool.log_l0[:, plain.size :], relational.log_proba)
    assert (pool.own_landmark[:, : plain.size] == 0).all()
    np.testing.assert_allclose(pool.own_landmark[:, plain.size :].sum(axis=0), 1.0)
    assert candidate_pool(plain_model, row).relational is None
    assert candidate_pool(model, row, max_symbols=1).relational is None


def test_a_middle_block_of_a_row_needs_a_relation(model, row):
    # The premise: no plain description of up to 3 symbols singles out o1 or o2 ...
    plain = candidate_set(model.lexicon_.symbols, 3)
    log_plain = listener_log_proba(model, row, plain)
    for target in (1, 2):
        assert not singles_out(log_plain, target, 0.5).any()
    # ... but the RSA speaker proposes a relational one, and the pragmatic listener reads it
    # back to the target.
    for target in ("o1", "o2"):
        first = rsa_describe(model, row, target, top_k=3)[0]
        assert model.lexicon_.parse_description(first.symbols).is_relational
        l1 = pragmatic_proba(model, row, first.symbols)
        assert row.object_ids[int(np.argmax(l1))] == target
        assert first.probability == pytest.approx(
            model.predict_proba(row, first.symbols)[row.object_ids.index(target)], abs=1e-12
        )


@pytest.mark.parametrize("relation_cost", [0.0, 0.5])
def test_rsa_speaker_with_relations_equals_brute_force(model, row, relation_cost):
    alternatives, log_s1 = _brute_force_speaker(model, row, 1.5, 0.2, relation_cost)
    for t, target in enumerate(row.object_ids):
        found = rsa_describe(
            model, row, target, top_k=6, alpha=1.5, cost=0.2, relation_cost=relation_cost
        )
        best = np.argsort(-log_s1[t], kind="stable")[:6]
        assert [d.symbols for d in found] == [alternatives[i][0] for i in best]


@pytest.mark.parametrize(("alpha", "cost", "relation_cost"), [(1.0, 0.1, 0.0), (2.0, 0.3, 0.5)])
def test_pragmatic_listener_with_relations_equals_brute_force(
    model, row, alpha, cost, relation_cost
):
    inside = ("red", "behind", "blue")
    plain = ("left", "red")
    outside = ("red", "next_to", "blue", "top", "small")  # 3 landmark symbols: not a candidate
    p_landmark = model.predict_proba(row, outside[2:])
    asked = [inside, plain, outside]
    got = pragmatic_proba_many(model, row, asked, alpha, cost, relation_cost=relation_cost)
    alternatives, log_s1 = _brute_force_speaker(model, row, alpha, cost, relation_cost)
    log_l1 = pragmatic_log_proba(log_s1)
    column = {words: j for j, (words, _) in enumerate(alternatives)}
    np.testing.assert_allclose(got[0], np.exp(log_l1[:, column[inside]]), atol=1e-12)
    np.testing.assert_allclose(got[1], np.exp(log_l1[:, column[plain]]), atol=1e-12)
    # The outside description joins the alternatives for its own reading only.
    extra = (outside, p_landmark)
    _, log_s1_extra = _brute_force_speaker(model, row, alpha, cost, relation_cost, extra)
    np.testing.assert_allclose(got[2], np.exp(pragmatic_log_proba(log_s1_extra)[:, -1]), atol=1e-12)


def test_pragmatic_describe_proposes_a_relation_when_it_wins(model, row):
    for target in ("o1", "o2"):
        found = describe(model, row, target, top_k=3, listener="pragmatic")
        first = found[0]
        assert first.singles_out and model.lexicon_.parse_description(first.symbols).is_relational
        t = row.object_ids.index(target)
        assert first.probability == pytest.approx(pragmatic_proba(model, row, first.symbols)[t])
    # The literal side keeps its own rule: relational first only when strictly shorter.
    literal = describe(model, row, "o1", top_k=3)
    assert literal[0].symbols == relational_describe(model, row, "o1", top_k=1)[0].symbols


def test_a_plain_model_keeps_the_plain_speaker_and_listener_exactly(plain_model, row):
    plain = candidate_set(plain_model.lexicon_.symbols, 3)
    log_l0 = listener_log_proba(plain_model, row, plain)
    log_s1 = speaker_log_proba(log_l0, plain.lengths)
    for t, target in enumerate(row.object_ids):
        found = rsa_describe(plain_model, row, target, top_k=5)
        best = np.argsort(-log_s1[t], kind="stable")[:5]
        assert [d.symbols for d in found] == [plain.symbols_of(int(i)) for i in best]
    log_l1 = listener_log_proba(plain_model, row, plain, "pragmatic")
    for i in (0, 20, 300):
        got = pragmatic_proba(plain_model, row, plain.symbols_of(i))
        np.testing.assert_allclose(got, np.exp(log_l1[:, i]), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("protocol", ["environment", "category"])
def test_listeners_cross_validate_relational_data_like_cross_validate(dataset, protocol):
    # Relational identifications only in category 1: held out by category, its fold's model has
    # no relations, and reads those descriptions by their referent words (as cross_validate).
    relations = set(load_lexicon().relations)
    small = dataset.subset([f"rel_{i}" for i in range(10)])
    kept = [
        i
        for i in small.identifications
        if small.environments[i.environment].category == 1 or not relations & set(i.description)
    ]
    data = Dataset(small.environments, kept)
    side_by_side = cross_validate_listeners(data, protocol)
    reference = cross_validate(data, protocol)
    assert side_by_side["n_identifications"] == reference.average["n_identifications"]
    for metric in ("t_lklh", "kl", "top1"):
        assert side_by_side["literal"][metric] == pytest.approx(reference.average[metric], rel=1e-6)
    by_category = side_by_side["by_category"]
    assert set(by_category) == {str(e.category) for e in data.environments.values()}
    assert sum(c["n_identifications"] for c in by_category.values()) == len(data)


def test_a_large_relation_cost_leaves_the_plain_speaker(model, row):
    plain = candidate_set(model.lexicon_.symbols, 3)
    log_s1 = speaker_log_proba(listener_log_proba(model, row, plain), plain.lengths)
    found = rsa_describe(model, row, "o3", top_k=4, relation_cost=1e3)
    best = np.argsort(-log_s1[3], kind="stable")[:4]
    assert [d.symbols for d in found] == [plain.symbols_of(int(i)) for i in best]
    with pytest.raises(ValueError, match="relation_cost"):
        rsa_describe(model, row, "o3", relation_cost=-1.0)
