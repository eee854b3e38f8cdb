"""Description generation: which words make the trained model pick a given object.

The exact generator scores every set of up to ``max_symbols`` lexicon symbols at once: the
model's per-symbol score columns ``S`` (objects x symbols, from :meth:`IdentificationModel.explain`)
times a 0/1 membership matrix ``M`` (candidates x symbols) give every candidate's scores
``S @ M.T``; one log-softmax over the objects gives log P(o | D; E) for all candidates.

Ranking rule of :func:`describe` (best first):

1. descriptions that *single out* the target come first: the target is the listener's strictly
   most probable object and its probability is at least ``threshold`` (default 0.5);
2. among those, fewer symbols first, then higher probability of the target;
3. the others follow, higher probability first, then fewer symbols;
4. remaining ties keep the candidate order (fewer symbols, then lexicon order).

The Incremental Algorithm (Dale & Reiter 1995) is the baseline: symbols are tried in a
preference order learned from training identifications (:func:`learn_preference_order`), and a
symbol is added when it is true of the target and rules out at least one remaining distractor.
"""

from __future__ import annotations

import collections
import functools
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.special import logsumexp

from backend.identification.dataset import Dataset
from backend.identification.environment import Environment
from backend.identification.model import IdentificationModel

DEFAULT_MAX_SYMBOLS = 3
MAX_SYMBOLS_LIMIT = 4
DEFAULT_TOP_K = 5
DEFAULT_THRESHOLD = 0.5
#: A symbol is true of an object if P(o | {s}) is at least this share of the best object's.
DEFAULT_EXTENSION_RATIO = 0.5
LISTENERS = ("literal", "pragmatic")


class TargetError(ValueError):
    """The target is not an object of the environment."""


@dataclass(frozen=True)
class Candidates:
    """Every set of 1..max_symbols distinct symbols, fewer symbols first, then lexicon order."""

    symbols: tuple[str, ...]
    membership: np.ndarray  # (n_candidates, n_symbols) 0/1
    lengths: np.ndarray  # (n_candidates,)
    members: tuple[tuple[int, ...], ...]

    @property
    def size(self) -> int:
        """Number of candidate descriptions."""
        return int(self.lengths.size)

    def symbols_of(self, index: int) -> tuple[str, ...]:
        """The symbols of candidate ``index``, in lexicon order."""
        return tuple(self.symbols[i] for i in self.members[index])


@functools.lru_cache(maxsize=16)
def candidate_set(symbols: tuple[str, ...], max_symbols: int) -> Candidates:
    """All subsets of 1..``max_symbols`` of ``symbols`` (15 symbols, 3: 575 candidates)."""
    check_max_symbols(max_symbols)
    members = tuple(
        combo
        for k in range(1, min(max_symbols, len(symbols)) + 1)
        for combo in itertools.combinations(range(len(symbols)), k)
    )
    membership = np.zeros((len(members), len(symbols)))
    rows = np.repeat(np.arange(len(members)), [len(m) for m in members])
    membership[rows, list(itertools.chain.from_iterable(members))] = 1.0
    membership.setflags(write=False)
    lengths = membership.sum(axis=1).astype(np.int64)
    return Candidates(symbols, membership, lengths, members)


def check_max_symbols(max_symbols: int) -> None:
    """Refuse a ``max_symbols`` outside 1..MAX_SYMBOLS_LIMIT."""
    if not isinstance(max_symbols, int) or not 1 <= max_symbols <= MAX_SYMBOLS_LIMIT:
        raise ValueError(
            f"max_symbols must be an integer from 1 to {MAX_SYMBOLS_LIMIT}, got {max_symbols!r}"
        )


def symbol_scores(model: IdentificationModel, environment: Environment) -> np.ndarray:
    """phi_s(o; E)^T beta_s for every object and lexicon symbol, shape (n_objects, n_symbols)."""
    symbols = model.lexicon_.symbols
    parts = model.explain(environment, symbols)
    return np.column_stack([parts[s] for s in symbols])


def candidate_log_proba(
    model: IdentificationModel, environment: Environment, candidates: Candidates
) -> np.ndarray:
    """log P(o | D; E) of every object under every candidate, shape (n_objects, n_candidates)."""
    scores = symbol_scores(model, environment) @ candidates.membership.T
    return scores - logsumexp(scores, axis=0, keepdims=True)


def target_index(environment: Environment, target: str) -> int:
    """The index of ``target`` among the environment's objects; :class:`TargetError` if absent."""
    try:
        return environment.object_ids.index(target)
    except ValueError:
        raise TargetError(
            f"target {target!r} is not an object of {environment.name}; "
            f"its objects are {', '.join(environment.object_ids)}"
        ) from None


@dataclass(frozen=True)
class GeneratedDescription:
    """A description for the target and the listener's probability of the target under it."""

    symbols: tuple[str, ...]
    probability: float
    singles_out: bool

    @property
    def text(self) -> str:
        """The symbols separated by spaces."""
        return " ".join(self.symbols)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready: description text, probability, whether it singles the target out."""
        return {
            "description": self.text,
            "probability": round(self.probability, 6),
            "singles_out": self.singles_out,
        }


def singles_out(log_p: np.ndarray, target: int, threshold: float) -> np.ndarray:
    """Per candidate: the target is the strict argmax and its probability >= ``threshold``."""
    others = np.delete(log_p, target, axis=0)
    best_other = others.max(axis=0) if others.size else np.full(log_p.shape[1], -np.inf)
    return (log_p[target] > best_other) & (np.exp(log_p[target]) >= threshold)


def rank_candidates(
    log_p_target: np.ndarray, single: np.ndarray, lengths: np.ndarray
) -> np.ndarray:
    """Candidate indices best first under the module's ranking rule (stable)."""
    # Keys, least significant first: lexsort sorts by the last key first.
    tiebreak = np.where(single, -log_p_target, lengths.astype(np.float64))
    primary = np.where(single, lengths.astype(np.float64), -log_p_target)
    return np.lexsort((tiebreak, primary, ~single))


def listener_log_proba(
    model: IdentificationModel,
    environment: Environment,
    candidates: Candidates,
    listener: str = "literal",
    alpha: float | None = None,
    cost: float | None = None,
) -> np.ndarray:
    """log L(o | D) of the chosen listener for all candidates, shape (n_objects, n_candidates)."""
    if listener not in LISTENERS:
        raise ValueError(f"listener must be one of {', '.join(LISTENERS)}, got {listener!r}")
    log_l0 = candidate_log_proba(model, environment, candidates)
    if listener == "literal":
        return log_l0
    from backend.identification import pragmatics

    return pragmatics.pragmatic_log_proba(
        pragmatics.speaker_log_proba(
            log_l0,
            candidates.lengths,
            pragmatics.DEFAULT_ALPHA if alpha is None else alpha,
            pragmatics.DEFAULT_COST if cost is None else cost,
        )
    )


def describe(
    model: IdentificationModel,
    environment: Environment,
    target: str,
    max_symbols: int = DEFAULT_MAX_SYMBOLS,
    top_k: int = DEFAULT_TOP_K,
    threshold: float = DEFAULT_THRESHOLD,
    listener: str = "literal",
) -> list[GeneratedDescription]:
    """The ``top_k`` best descriptions of ``target`` (exact search, ranking rule above)."""
    if top_k < 1:
        raise ValueError(f"top_k must be at least 1, got {top_k!r}")
    t = target_index(environment, target)
    candidates = candidate_set(model.lexicon_.symbols, max_symbols)
    log_p = listener_log_proba(model, environment, candidates, listener)
    single = singles_out(log_p, t, threshold)
    order = rank_candidates(log_p[t], single, candidates.lengths)[:top_k]
    probability = np.exp(log_p[t])
    found = [
        GeneratedDescription(candidates.symbols_of(int(i)), float(probability[i]), bool(single[i]))
        for i in order
    ]
    if model.lexicon_.relations and listener == "literal" and max_symbols >= 2:
        relational = relational_describe(model, environment, target, max_symbols, top_k, threshold)
        found = _prefer_shorter_relational(found, relational)[:top_k]
    return found


def _prefer_shorter_relational(
    plain: list[GeneratedDescription], relational: list[GeneratedDescription]
) -> list[GeneratedDescription]:
    """Relational descriptions that single the target out with fewer words than every plain one
    that does go first; the plain ranking follows (a tie in length keeps the plain one)."""
    plain_best = min((len(d.symbols) for d in plain if d.singles_out), default=None)
    shorter = [
        d
        for d in relational
        if d.singles_out and (plain_best is None or len(d.symbols) < plain_best)
    ]
    return shorter + plain


def relational_describe(
    model: IdentificationModel,
    environment: Environment,
    target: str,
    max_symbols: int = DEFAULT_MAX_SYMBOLS,
    top_k: int = DEFAULT_TOP_K,
    threshold: float = DEFAULT_THRESHOLD,
) -> list[GeneratedDescription]:
    """The best ``[referent symbol] relation landmark-symbols`` descriptions of ``target`` (at
    most ``max_symbols`` words in all; exact over the model's relations), ranked like
    :func:`describe`. Each landmark set's distribution and expected relation features are
    computed once per relation, all candidates at once."""
    from backend.identification.relations import pair_features

    t = target_index(environment, target)
    symbols = model.lexicon_.symbols
    scores = symbol_scores(model, environment)  # (n_objects, n_symbols)
    landmarks = candidate_set(symbols, max(1, min(2, max_symbols - 1)))
    lm_scores = scores @ landmarks.membership.T
    p_lm = np.exp(lm_scores - logsumexp(lm_scores, axis=0, keepdims=True))  # (n, n_landmarks)
    referents: list[tuple[int, ...]] = [()] + [(i,) for i in range(len(symbols))]
    n = environment.n_objects
    ref_scores = np.column_stack(
        [scores[:, list(r)].sum(axis=1) if r else np.zeros(n) for r in referents]
    )
    # A landmark description must itself single out one object for the model.
    definite = p_lm.max(axis=0) >= threshold
    rest = np.maximum(1.0 - p_lm, 1e-12)  # sum_{l != o} P_j(l), since P_j sums to one
    out: list[tuple[tuple[str, ...], float, bool]] = []
    for relation, gamma in model.relation_coef_.items():
        psi = pair_features(environment, model.relation_groups_[relation]) @ gamma  # (n, n)
        np.fill_diagonal(psi, 0.0)
        # term[o, j] = sum_{l != o} P_j(l) psi[o, l] / sum_{l != o} P_j(l), all j at once.
        term = (psi @ p_lm) / rest if n > 1 else np.zeros_like(p_lm)
        total = ref_scores[:, :, None] + term[:, None, :]  # (n, n_referents, n_landmarks)
        log_p = total - logsumexp(total, axis=0, keepdims=True)
        words = np.array([len(r) for r in referents])[:, None] + 1 + landmarks.lengths[None, :]
        others = np.delete(log_p, t, axis=0).max(axis=0, initial=-np.inf)
        single = (log_p[t] > others) & (np.exp(log_p[t]) >= threshold)
        for r, j in zip(*np.nonzero((words <= max_symbols) & definite[None, :]), strict=True):
            text = (
                *(symbols[i] for i in referents[r]),
                relation,
                *landmarks.symbols_of(int(j)),
            )
            out.append((text, float(np.exp(log_p[t, r, j])), bool(single[r, j])))
    out.sort(key=lambda d: (not d[2], len(d[0]) if d[2] else -d[1], -d[1] if d[2] else 0))
    return [GeneratedDescription(w, p, single) for w, p, single in out[:top_k]]


# ------------------------------------------------------------------ the Incremental Algorithm


def learn_preference_order(model: IdentificationModel, dataset: Dataset) -> tuple[str, ...]:
    """Symbols by mean gain in the selected objects' probability when the symbol is added.

    For every identification and every symbol s of its description D, the gain is
    P(selected | D) - P(selected | D without s) under ``model`` (uniform when D is {s}),
    averaged per symbol over its uses; symbols never used come last, in lexicon order.
    """
    symbols = model.lexicon_.symbols
    total = dict.fromkeys(symbols, 0.0)
    uses = dict.fromkeys(symbols, 0)
    answers = collections.Counter(
        (i.environment, model.lexicon_.parse(i.description), frozenset(i.selected))
        for i in dataset.identifications
    )
    for (env_name, description, selected), count in answers.items():
        env = dataset.environments[env_name]
        chosen = np.fromiter((o in selected for o in env.object_ids), dtype=bool)
        full = model.predict_proba(env, description)[chosen].sum()
        for s in description:
            rest = tuple(x for x in description if x != s)
            without = (
                model.predict_proba(env, rest)[chosen].sum()
                if rest
                else chosen.sum() / env.n_objects
            )
            total[s] += count * (full - without)
            uses[s] += count
    gain = {s: total[s] / uses[s] if uses[s] else -np.inf for s in symbols}
    return tuple(sorted(symbols, key=lambda s: -gain[s]))  # stable: ties keep lexicon order


def symbol_extensions(
    model: IdentificationModel, environment: Environment, ratio: float = DEFAULT_EXTENSION_RATIO
) -> np.ndarray:
    """Which objects each symbol is true of, (n_objects, n_symbols) bool: P(o|{s}) >= ratio*max."""
    scores = symbol_scores(model, environment)
    log_p = scores - logsumexp(scores, axis=0, keepdims=True)
    return log_p >= np.log(ratio) + log_p.max(axis=0, keepdims=True)


def incremental_describe(
    model: IdentificationModel,
    environment: Environment,
    target: str,
    preference: Sequence[str],
    ratio: float = DEFAULT_EXTENSION_RATIO,
    threshold: float = DEFAULT_THRESHOLD,
) -> GeneratedDescription:
    """Dale & Reiter's Incremental Algorithm with the model's symbol extensions.

    Walks ``preference``; adds a symbol true of the target that rules out at least one remaining
    distractor; stops once no distractor remains (or the symbols run out, leaving it ambiguous).
    """
    t = target_index(environment, target)
    extension = symbol_extensions(model, environment, ratio)
    column = {s: i for i, s in enumerate(model.lexicon_.symbols)}
    distractors = np.ones(environment.n_objects, dtype=bool)
    distractors[t] = False
    chosen: list[str] = []
    for s in preference:
        if not distractors.any():
            break
        applies = extension[:, column[s]]
        if applies[t] and (distractors & ~applies).any():
            chosen.append(s)
            distractors &= applies
    if not chosen:  # nothing rules anything out: the most preferred symbol true of the target
        chosen = [next((s for s in preference if extension[t, column[s]]), preference[0])]
    p = model.predict_proba(environment, chosen)
    single = bool(p[t] > np.delete(p, t).max(initial=-1.0) and p[t] >= threshold)
    return GeneratedDescription(tuple(chosen), float(p[t]), single)
