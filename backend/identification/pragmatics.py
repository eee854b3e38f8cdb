"""Rational Speech Acts on top of the trained model (Frank & Goodman 2012).

L0(o | D) is the trained (literal) model. Over a candidate set of descriptions (every set of up
to 3 lexicon symbols, plus the description asked about when it is not among them):

    S1(D | o) = exp(alpha (log L0(o | D) - cost |D|)) / Z(o),
    Z(o)      = sum_{D'} exp(alpha (log L0(o | D') - cost |D'|))
    L1(o | D) = S1(D | o) P(o) / sum_{o'} S1(D | o') P(o'),   P uniform.

The speaker generates by ranking S1(D | target); the pragmatic listener reads a description by
L1. :func:`cross_validate_listeners` scores both listeners on the same held-out folds as
``evaluation.cross_validate``.
"""

from __future__ import annotations

import collections
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.special import logsumexp, xlogy

from backend.identification.dataset import Dataset, target_distribution
from backend.identification.describe import (
    DEFAULT_MAX_SYMBOLS,
    DEFAULT_RELATION_COST,
    DEFAULT_THRESHOLD,
    CandidatePool,
    Candidates,
    GeneratedDescription,
    candidate_pool,
    singles_out,
    speaker_log_l0,
    target_index,
)
from backend.identification.environment import Environment
from backend.identification.evaluation import PROTOCOLS, _fold_assignment
from backend.identification.lexicon import Lexicon, StructuredDescription, load_lexicon
from backend.identification.model import IdentificationModel

DEFAULT_ALPHA = 1.0
DEFAULT_COST = 0.1


def _check_rsa(alpha: float, cost: float) -> None:
    if not (np.isfinite(alpha) and alpha > 0):
        raise ValueError(f"alpha must be a finite number > 0, got {alpha!r}")
    if not (np.isfinite(cost) and cost >= 0):
        raise ValueError(f"cost must be a finite number >= 0, got {cost!r}")


def speaker_log_proba(
    log_l0: np.ndarray,
    lengths: np.ndarray,
    alpha: float = DEFAULT_ALPHA,
    cost: float = DEFAULT_COST,
) -> np.ndarray:
    """log S1(D | o), (n_objects, n_candidates), each row normalised over the candidates."""
    _check_rsa(alpha, cost)
    utility = alpha * (log_l0 - cost * lengths[None, :])
    return utility - logsumexp(utility, axis=1, keepdims=True)


def pragmatic_log_proba(log_s1: np.ndarray) -> np.ndarray:
    """log L1(o | D) with a uniform prior, (n_objects, n_candidates), normalised over objects."""
    return log_s1 - logsumexp(log_s1, axis=0, keepdims=True)


def rsa_describe(
    model: IdentificationModel,
    environment: Environment,
    target: str,
    max_symbols: int = DEFAULT_MAX_SYMBOLS,
    top_k: int = 5,
    alpha: float = DEFAULT_ALPHA,
    cost: float = DEFAULT_COST,
    threshold: float = DEFAULT_THRESHOLD,
    relation_cost: float = DEFAULT_RELATION_COST,
) -> list[GeneratedDescription]:
    """The RSA speaker's ``top_k`` descriptions of ``target`` by S1(D | target), best first.

    The alternatives are :func:`describe.candidate_pool`'s: the plain candidates and, for a
    model with relations, the relational ones (landmark sets that single out one object at
    ``threshold``). ``probability`` is the literal listener's P(target | D), as for the exact
    generator.
    """
    if top_k < 1:
        raise ValueError(f"top_k must be at least 1, got {top_k!r}")
    t = target_index(environment, target)
    pool = candidate_pool(model, environment, max_symbols, threshold)
    log_s1 = speaker_log_proba(pool.speaker_log_l0(relation_cost), pool.lengths, alpha, cost)
    order = np.argsort(-log_s1[t], kind="stable")[:top_k]
    single = singles_out(pool.log_l0, t, threshold)
    return [
        GeneratedDescription(
            pool.symbols_of(int(i)), float(np.exp(pool.log_l0[t, i])), bool(single[i])
        )
        for i in order
    ]


def _membership_of(candidates: Candidates, symbols: Sequence[str]) -> np.ndarray:
    column = {s: i for i, s in enumerate(candidates.symbols)}
    row = np.zeros(len(candidates.symbols))
    row[[column[s] for s in symbols]] = 1.0
    return row


def pragmatic_proba(
    model: IdentificationModel,
    environment: Environment,
    description: str | Sequence[str],
    alpha: float = DEFAULT_ALPHA,
    cost: float = DEFAULT_COST,
    max_symbols: int = DEFAULT_MAX_SYMBOLS,
    relation_cost: float = DEFAULT_RELATION_COST,
) -> np.ndarray:
    """L1(o | D) for every object, in the environment's order (sums to 1)."""
    return pragmatic_proba_many(
        model, environment, [description], alpha, cost, max_symbols, relation_cost
    )[0]


def pragmatic_proba_many(
    model: IdentificationModel,
    environment: Environment,
    descriptions: Sequence[str | Sequence[str]],
    alpha: float = DEFAULT_ALPHA,
    cost: float = DEFAULT_COST,
    max_symbols: int = DEFAULT_MAX_SYMBOLS,
    relation_cost: float = DEFAULT_RELATION_COST,
) -> np.ndarray:
    """L1(o | D) for several descriptions of one environment, shape (n_descriptions, n_objects).

    The speaker's alternatives are :func:`describe.candidate_pool`'s (plain and, for a model
    with relations, relational). Each description outside them joins the alternatives for its
    own reading only (it never changes another description's normaliser).
    """
    _check_rsa(alpha, cost)
    parsed = [model.lexicon_.parse_description(d) for d in descriptions]
    pool = candidate_pool(model, environment, max_symbols)
    utility = alpha * (pool.speaker_log_l0(relation_cost) - cost * pool.lengths[None, :])
    log_z = logsumexp(utility, axis=1)  # (n_objects,)
    asked_utility = np.empty((environment.n_objects, len(parsed)))
    outside = np.zeros(len(parsed), dtype=bool)
    plain = [k for k, d in enumerate(parsed) if not d.is_relational]
    if plain:
        asked_utility[:, plain] = _plain_utility(
            model, environment, pool.plain, [parsed[k].referent for k in plain], alpha, cost
        )
        outside[plain] = [len(parsed[k].referent) > max_symbols for k in plain]
    for k, d in enumerate(parsed):
        if d.is_relational:
            asked_utility[:, k], outside[k] = _relational_utility(
                model, environment, pool, utility, d, alpha, cost, relation_cost
            )
    log_z_each = np.where(
        outside[None, :], np.logaddexp(log_z[:, None], asked_utility), log_z[:, None]
    )
    log_s1 = asked_utility - log_z_each
    return np.exp(pragmatic_log_proba(log_s1)).T


def _plain_utility(
    model: IdentificationModel,
    environment: Environment,
    candidates: Candidates,
    descriptions: Sequence[tuple[str, ...]],
    alpha: float,
    cost: float,
) -> np.ndarray:
    """The speaker's utility of plain descriptions, (n_objects, n)."""
    asked = np.array([_membership_of(candidates, d) for d in descriptions])  # (n, n_symbols)
    scores = model.explain(environment, candidates.symbols)
    per_symbol = np.column_stack([scores[s] for s in candidates.symbols])
    asked_scores = per_symbol @ asked.T  # (n_objects, n)
    asked_log_l0 = asked_scores - logsumexp(asked_scores, axis=0, keepdims=True)
    return alpha * (asked_log_l0 - cost * asked.sum(axis=1)[None, :])


def _relational_utility(
    model: IdentificationModel,
    environment: Environment,
    pool: CandidatePool,
    utility: np.ndarray,
    description: StructuredDescription,
    alpha: float,
    cost: float,
    relation_cost: float,
) -> tuple[np.ndarray, bool]:
    """The speaker's utility of a relational description (n_objects,), and whether it lies
    outside the alternatives (then it is read by the model itself)."""
    found = pool.relational.find(description) if pool.relational is not None else None
    if found is not None:
        return utility[:, pool.plain.size + found], False
    scores = model.decision_function(environment, description.words)
    log_l0 = speaker_log_l0(
        scores - logsumexp(scores),
        model.predict_proba(environment, description.landmark),
        relation_cost,
    )
    return alpha * (log_l0 - cost * len(description.words)), True


# ----------------------------------------------------------------------------- cross-validation


def _readable(
    model: IdentificationModel, lexicon: Lexicon, words: Sequence[str]
) -> tuple[str, ...] | None:
    """The description as ``model`` reads it: a relation it has no parameters for (a fold
    trained without it) is dropped with its landmark, as ``evaluation.cross_validate`` scores
    it; None when no referent word is left (the reading is then uniform)."""
    parsed = lexicon.parse_description(words)
    if parsed.relation is None or parsed.relation in model.lexicon_.relations:
        return parsed.words
    return parsed.referent or None


def _listener_scores(
    model: IdentificationModel,
    dataset: Dataset,
    env_names: Sequence[str],
    alpha: float,
    cost: float,
    floor: float,
    lexicon: Lexicon,
    relation_cost: float,
) -> dict[Any, dict[str, float]]:
    """Per environment category: summed t_lklh, KL, top-1 of both listeners and the count of
    identifications, over the identifications in ``env_names``."""
    wanted = set(env_names)
    answers = collections.Counter(
        (i.environment, _readable(model, lexicon, i.description), frozenset(i.selected))
        for i in dataset.identifications
        if i.environment in wanted
    )
    by_env: dict[str, list[tuple[tuple[str, ...] | None, frozenset[str], int]]] = {}
    for (env_name, desc, selected), count in answers.items():
        by_env.setdefault(env_name, []).append((desc, selected, count))
    out: dict[Any, dict[str, float]] = {}
    for env_name, items in by_env.items():
        env = dataset.environments[env_name]
        sums = out.setdefault(env.category, collections.defaultdict(float))
        descriptions = [d for d, _, _ in items]
        literal, pragmatic = _both_listeners(model, env, descriptions, alpha, cost, relation_cost)
        for k, (_, selected, count) in enumerate(items):
            p = target_distribution(env.object_ids, selected, floor)
            chosen = np.fromiter((o in selected for o in env.object_ids), dtype=bool)
            for name, q in (("literal", literal[k]), ("pragmatic", pragmatic[k])):
                q = np.clip(q, 1e-300, None)
                sums[f"{name}_t_lklh"] += count * q[chosen].sum()
                sums[f"{name}_kl"] += count * float(np.sum(xlogy(p, p) - p * np.log(q)))
                sums[f"{name}_top1"] += count * float(chosen[int(np.argmax(q))])
            sums["n"] += count
    return out


def _both_listeners(
    model: IdentificationModel,
    env: Environment,
    descriptions: Sequence[tuple[str, ...] | None],
    alpha: float,
    cost: float,
    relation_cost: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Literal and pragmatic readings (n_descriptions, n_objects); uniform for None."""
    literal = np.full((len(descriptions), env.n_objects), 1.0 / env.n_objects)
    pragmatic = literal.copy()
    read = [k for k, d in enumerate(descriptions) if d is not None]
    if read:
        words = [d for d in descriptions if d is not None]
        literal[read] = [model.predict_proba(env, d) for d in words]
        pragmatic[read] = pragmatic_proba_many(
            model, env, words, alpha, cost, relation_cost=relation_cost
        )
    return literal, pragmatic


def _metrics(sums: dict[str, float]) -> dict[str, Any]:
    n = sums["n"]
    return {
        "n_identifications": int(n),
        **{
            listener: {m: sums[f"{listener}_{m}"] / n for m in ("t_lklh", "kl", "top1")}
            for listener in ("literal", "pragmatic")
        },
    }


def cross_validate_listeners(
    dataset: Dataset,
    protocol: str = "environment",
    model: IdentificationModel | None = None,
    alpha: float = DEFAULT_ALPHA,
    cost: float = DEFAULT_COST,
    relation_cost: float = DEFAULT_RELATION_COST,
) -> dict[str, Any]:
    """Held-out t_lklh, KL and top-1 of the literal and the pragmatic listener, side by side,
    overall and per environment category (``by_category``).

    The folds are ``evaluation.cross_validate``'s (one per environment or per category); each
    fold's model is trained without the held-out environments.
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}")
    template = model if model is not None else IdentificationModel()
    lexicon = template.lexicon if template.lexicon is not None else load_lexicon()
    names = tuple(dataset.environments)
    folds = _fold_assignment(names, [dataset.environments[n].category for n in names], protocol)
    per_category: dict[Any, dict[str, float]] = collections.defaultdict(
        lambda: collections.defaultdict(float)
    )
    for fold in np.unique(folds[folds >= 0]):
        test = [n for n, f in zip(names, folds, strict=True) if f == fold]
        train = [n for n in names if n not in test]
        train_set = dataset.subset(train)
        if len(train_set) == 0:
            continue
        fitted = IdentificationModel(lexicon=template.lexicon, **template.get_params())
        fitted.fit(train_set)
        scores = _listener_scores(
            fitted, dataset, test, alpha, cost, template.target_floor, lexicon, relation_cost
        )
        for category, sums in scores.items():
            for key, value in sums.items():
                per_category[category][key] += float(value)
    totals: dict[str, float] = collections.defaultdict(float)
    for sums in per_category.values():
        for key, value in sums.items():
            totals[key] += value
    if totals["n"] == 0:
        raise ValueError(f"leave-one-{protocol}-out found no held-out identifications")
    categories = sorted(c for c in per_category if c is not None)
    return {
        "protocol": protocol,
        "alpha": alpha,
        "cost": cost,
        "relation_cost": relation_cost,
        **_metrics(totals),
        "by_category": {str(c): _metrics(per_category[c]) for c in categories},
    }
