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
from backend.identification.lexicon import StructuredDescription, load_lexicon
from backend.identification.model import IdentificationModel

DEFAULT_MAX_SYMBOLS = 3
MAX_SYMBOLS_LIMIT = 4
DEFAULT_TOP_K = 5
DEFAULT_THRESHOLD = 0.5
#: A symbol is true of an object if P(o | {s}) is at least this share of the best object's.
DEFAULT_EXTENSION_RATIO = 0.5
LISTENERS = ("literal", "pragmatic")
#: The RSA speaker's extra cost (nats) of a relational description over its words' cost
#: (``docs/describe.md``: chosen from a sweep on the synthetic seed crowd).
DEFAULT_RELATION_COST = 0.5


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
    """log L(o | D) of the chosen listener for the plain ``candidates`` alone (no relational
    alternatives), shape (n_objects, n_candidates)."""
    check_listener(listener)
    log_l0 = candidate_log_proba(model, environment, candidates)
    if listener == "literal":
        return log_l0
    return _pragmatic(log_l0, candidates.lengths, alpha, cost)


def check_listener(listener: str) -> None:
    """Refuse a listener other than ``literal`` or ``pragmatic``."""
    if listener not in LISTENERS:
        raise ValueError(f"listener must be one of {', '.join(LISTENERS)}, got {listener!r}")


def _pragmatic(
    log_l0: np.ndarray, lengths: np.ndarray, alpha: float | None, cost: float | None
) -> np.ndarray:
    """log L1 over the candidates whose literal readings are ``log_l0``."""
    from backend.identification import pragmatics

    return pragmatics.pragmatic_log_proba(
        pragmatics.speaker_log_proba(
            log_l0,
            lengths,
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
    """The ``top_k`` best descriptions of ``target`` (exact search, ranking rule above).

    With a model that has relations, relational descriptions are candidates too; one goes first
    only when it singles the target out with fewer words than every plain one that does. The
    pragmatic listener reads every candidate against all of them (plain and relational).
    """
    if top_k < 1:
        raise ValueError(f"top_k must be at least 1, got {top_k!r}")
    check_listener(listener)
    t = target_index(environment, target)
    pool = candidate_pool(model, environment, max_symbols, threshold)
    log_p = pool.log_l0
    if listener == "pragmatic":
        log_p = _pragmatic(pool.speaker_log_l0(DEFAULT_RELATION_COST), pool.lengths, None, None)
    plain = pool.plain
    log_plain = log_p[:, : plain.size]
    single = singles_out(log_plain, t, threshold)
    order = rank_candidates(log_plain[t], single, plain.lengths)[:top_k]
    probability = np.exp(log_plain[t])
    found = [
        GeneratedDescription(plain.symbols_of(int(i)), float(probability[i]), bool(single[i]))
        for i in order
    ]
    if pool.relational is not None and pool.relational.size:
        relational = _rank_relational(pool.relational, log_p[:, plain.size :], t, threshold, top_k)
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


# ------------------------------------------------------------------ relational candidates


@dataclass(frozen=True)
class RelationalLayout:
    """Every ``[referent symbol] relation landmark-symbols`` description of at most
    ``max_symbols`` words (1-2 landmark symbols): relation-major, then the referent (none
    first, then lexicon order), then the landmark set (candidate order). It depends on the
    lexicon only, so it is cached."""

    symbols: tuple[str, ...]
    relations: tuple[str, ...]
    landmarks: Candidates
    relation: np.ndarray  # (n,) index into relations
    referent: np.ndarray  # (n,) -1 for no referent word, else a symbol index
    landmark: np.ndarray  # (n,) index into the landmark candidates
    lengths: np.ndarray  # (n,) words, the relation word included

    @functools.cached_property
    def _rows(self) -> dict[tuple[int, int, frozenset[int]], int]:
        members = self.landmarks.members
        parts = zip(
            self.relation.tolist(), self.referent.tolist(), self.landmark.tolist(), strict=True
        )
        return {(r, o, frozenset(members[j])): i for i, (r, o, j) in enumerate(parts)}

    def row_of(self, description: StructuredDescription) -> int | None:
        """The layout row of a parsed relational description (None if it is not one)."""
        if description.relation not in self.relations or len(description.referent) > 1:
            return None
        column = {s: i for i, s in enumerate(self.symbols)}
        referent = column[description.referent[0]] if description.referent else -1
        landmark = frozenset(column[s] for s in description.landmark)
        key = (self.relations.index(description.relation), referent, landmark)
        return self._rows.get(key)


@functools.lru_cache(maxsize=16)
def relational_layout(
    symbols: tuple[str, ...], relations: tuple[str, ...], max_symbols: int
) -> RelationalLayout:
    """The relational descriptions of at most ``max_symbols`` words over ``relations``."""
    check_max_symbols(max_symbols)
    landmarks = candidate_set(symbols, max(1, min(2, max_symbols - 1)))
    referent = np.arange(-1, len(symbols))
    words = (referent >= 0).astype(np.int64)[:, None] + 1 + landmarks.lengths[None, :]
    ref, lm = np.nonzero(words <= max_symbols)  # row-major: referent, then landmark
    k = len(relations)
    arrays = (
        np.repeat(np.arange(k), ref.size),
        np.tile(referent[ref], k),
        np.tile(lm, k),
        np.tile(words[ref, lm], k),
    )
    for a in arrays:
        a.setflags(write=False)
    return RelationalLayout(symbols, relations, landmarks, *arrays)


@dataclass(frozen=True)
class RelationalCandidates:
    """The relational descriptions (of a :class:`RelationalLayout`) whose landmark symbols
    single out one object of the environment, and log P(o | D; E) of every object under each,
    ``log_proba`` (n_objects, n_candidates); ``landmark_proba`` is P(o | landmark symbols) of
    every object under each candidate's landmark set, the same shape."""

    layout: RelationalLayout
    index: np.ndarray  # (n_candidates,) rows of the layout kept, ascending
    log_proba: np.ndarray
    landmark_proba: np.ndarray

    @property
    def size(self) -> int:
        """Number of candidate descriptions."""
        return int(self.index.size)

    @property
    def lengths(self) -> np.ndarray:
        """Words of each candidate, the relation word included."""
        return self.layout.lengths[self.index]

    def parts_of(self, i: int) -> tuple[tuple[str, ...], str, tuple[str, ...]]:
        """Candidate ``i``'s referent symbols, relation and landmark symbols (lexicon order)."""
        row = int(self.index[i])
        referent = int(self.layout.referent[row])
        return (
            (self.layout.symbols[referent],) if referent >= 0 else (),
            self.layout.relations[int(self.layout.relation[row])],
            self.layout.landmarks.symbols_of(int(self.layout.landmark[row])),
        )

    def symbols_of(self, i: int) -> tuple[str, ...]:
        """Candidate ``i``'s words: referent symbol, relation, landmark symbols."""
        referent, relation, landmark = self.parts_of(i)
        return (*referent, relation, *landmark)

    def find(self, description: StructuredDescription) -> int | None:
        """The index of a parsed relational description among the candidates (None if absent)."""
        row = self.layout.row_of(description)
        if row is None:
            return None
        at = int(np.searchsorted(self.index, row))
        return at if at < self.size and self.index[at] == row else None


def relational_candidates(
    model: IdentificationModel,
    environment: Environment,
    max_symbols: int = DEFAULT_MAX_SYMBOLS,
    landmark_threshold: float = DEFAULT_THRESHOLD,
    scores: np.ndarray | None = None,
) -> RelationalCandidates:
    """Every relational candidate of at most ``max_symbols`` words over the model's relations
    that ``environment`` can be read with (:meth:`IdentificationModel.readable_relations`),
    with log P(o | D; E), all at once: each landmark set's distribution and expected relation
    features are computed once per relation. A landmark set is kept only when it singles out one
    object for the model (its best object has P >= ``landmark_threshold``). ``scores`` are the
    :func:`symbol_scores`, if already computed."""
    relations = model.readable_relations(environment)
    layout = relational_layout(model.lexicon_.symbols, relations, max_symbols)
    scores = symbol_scores(model, environment) if scores is None else scores
    lm_scores = scores @ layout.landmarks.membership.T
    p_lm = np.exp(lm_scores - logsumexp(lm_scores, axis=0, keepdims=True))  # (n, n_landmarks)
    keep = np.flatnonzero((p_lm.max(axis=0) >= landmark_threshold)[layout.landmark])
    terms = _relation_terms(model, environment, layout.relations, p_lm)  # (n_rel, n, n_lm)
    referent_scores = np.column_stack([np.zeros(environment.n_objects), scores])
    total = (
        referent_scores[:, layout.referent[keep] + 1]
        + terms[layout.relation[keep], :, layout.landmark[keep]].T
    )
    log_p = total - logsumexp(total, axis=0, keepdims=True)
    return RelationalCandidates(layout, keep, log_p, p_lm[:, layout.landmark[keep]])


def _relation_terms(
    model: IdentificationModel,
    environment: Environment,
    relations: tuple[str, ...],
    p_landmark: np.ndarray,
) -> np.ndarray:
    """psibar_r(o)^T gamma_r under every landmark distribution (columns of ``p_landmark``),
    shape (n_relations, n_objects, n_landmarks); each pairwise group is computed once."""
    from backend.identification.relations import PAIR_GROUPS

    n = environment.n_objects
    if n < 2 or not relations:
        return np.zeros((len(relations), *p_landmark.shape))
    parameters = [model.relation_parameters(environment, r) for r in relations]
    groups = {g for gs, _ in parameters for g in gs}
    psi_of = {g: PAIR_GROUPS[g].compute(environment) for g in sorted(groups)}
    rest = np.maximum(1.0 - p_landmark, 1e-12)  # sum_{l != o} P_j(l), since P_j sums to one
    out = np.empty((len(relations), *p_landmark.shape))
    for k, (relation_groups, gamma) in enumerate(parameters):
        psi = np.concatenate([psi_of[g] for g in relation_groups], axis=-1)
        weighted = psi @ gamma  # (n, n)
        np.fill_diagonal(weighted, 0.0)
        # term[o, j] = sum_{l != o} P_j(l) psi[o, l] / sum_{l != o} P_j(l), all j at once.
        out[k] = (weighted @ p_landmark) / rest
    return out


def _rank_relational(
    candidates: RelationalCandidates,
    log_p: np.ndarray,
    target: int,
    threshold: float,
    top_k: int,
) -> list[GeneratedDescription]:
    """The ``top_k`` best relational candidates under ``log_p`` (n_objects, n_candidates):
    those that single the target out first, fewer words then higher probability; then the
    others by probability; ties keep the candidate order."""
    single = singles_out(log_p, target, threshold)
    p = np.exp(log_p[target])
    lengths = candidates.lengths.astype(np.float64)
    order = np.lexsort((np.where(single, -p, 0.0), np.where(single, lengths, -p), ~single))
    return [
        GeneratedDescription(candidates.symbols_of(int(i)), float(p[i]), bool(single[i]))
        for i in order[:top_k]
    ]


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
    :func:`describe` (:func:`relational_candidates` gives them all)."""
    t = target_index(environment, target)
    candidates = relational_candidates(model, environment, max_symbols, threshold)
    return _rank_relational(candidates, candidates.log_proba, t, threshold, top_k)


# ------------------------------------------------------------------ one candidate set


@dataclass(frozen=True)
class CandidatePool:
    """The plain candidates followed by the relational ones (None for a plain model, below 2
    words or 2 objects), as one set: ``log_l0`` (n_objects, n_plain + n_relational), ``lengths``
    and ``own_landmark``, the chance that a candidate's landmark words pick the object itself
    (0 for plain candidates): a speaker does not use the referent as its own landmark."""

    plain: Candidates
    relational: RelationalCandidates | None
    log_l0: np.ndarray
    lengths: np.ndarray
    own_landmark: np.ndarray  # (n_objects, n_candidates) P(o | landmark symbols)

    def speaker_log_l0(self, relation_cost: float = 0.0) -> np.ndarray:
        """log L0 as the speaker weighs it (:func:`speaker_log_l0`), with ``relation_cost``
        nats more for every relational candidate."""
        if not (np.isfinite(relation_cost) and relation_cost >= 0):
            raise ValueError(f"relation_cost must be a finite number >= 0, got {relation_cost!r}")
        if self.relational is None:
            return self.log_l0
        extra = np.where(np.arange(self.size) >= self.plain.size, relation_cost, 0.0)
        return speaker_log_l0(self.log_l0, self.own_landmark, extra)

    @property
    def size(self) -> int:
        """Number of candidate descriptions, plain and relational."""
        return int(self.lengths.size)

    def symbols_of(self, i: int) -> tuple[str, ...]:
        """The words of candidate ``i`` (plain ones first)."""
        if i < self.plain.size:
            return self.plain.symbols_of(i)
        assert self.relational is not None
        return self.relational.symbols_of(i - self.plain.size)


def candidate_pool(
    model: IdentificationModel,
    environment: Environment,
    max_symbols: int = DEFAULT_MAX_SYMBOLS,
    landmark_threshold: float = DEFAULT_THRESHOLD,
) -> CandidatePool:
    """Every plain candidate of up to ``max_symbols`` symbols and, for a model with relations,
    every relational one (:func:`relational_candidates`), with log L0, in one set."""
    plain = candidate_set(model.lexicon_.symbols, max_symbols)
    scores = symbol_scores(model, environment)
    plain_scores = scores @ plain.membership.T
    log_plain = plain_scores - logsumexp(plain_scores, axis=0, keepdims=True)
    if not model.lexicon_.relations or max_symbols < 2 or environment.n_objects < 2:
        return CandidatePool(plain, None, log_plain, plain.lengths, np.zeros_like(log_plain))
    relational = relational_candidates(model, environment, max_symbols, landmark_threshold, scores)
    return CandidatePool(
        plain,
        relational,
        np.hstack([log_plain, relational.log_proba]),
        np.concatenate([plain.lengths, relational.lengths]),
        np.hstack([np.zeros_like(log_plain), relational.landmark_proba]),
    )


#: The smallest chance, for the speaker, that a landmark reading misses the referent.
MIN_LANDMARK_MISS = 1e-12


def speaker_log_l0(
    log_l0: np.ndarray, own_landmark: np.ndarray, extra_cost: np.ndarray | float = 0.0
) -> np.ndarray:
    """log L0(o | D) + log(1 - P(o | D_lm)) - extra cost: the speaker discounts a relational
    description by the chance that its landmark words pick the referent itself (plain ones:
    P = 0) and by its extra cost (per candidate)."""
    return log_l0 + np.log(np.maximum(1.0 - own_landmark, MIN_LANDMARK_MISS)) - extra_cost


# ------------------------------------------------------------------ the Incremental Algorithm


def learn_preference_order(model: IdentificationModel, dataset: Dataset) -> tuple[str, ...]:
    """Symbols by mean gain in the selected objects' probability when the symbol is added.

    For every plain identification and every symbol s of its description D, the gain is
    P(selected | D) - P(selected | D without s) under ``model`` (uniform when D is {s}),
    averaged per symbol over its uses; symbols never used come last, in lexicon order.
    Relational identifications are left out: the Incremental Algorithm here is plain.
    """
    symbols = model.lexicon_.symbols
    total = dict.fromkeys(symbols, 0.0)
    uses = dict.fromkeys(symbols, 0)
    lexicon = model.lexicon if model.lexicon is not None else load_lexicon()
    parsed = ((i, lexicon.parse_description(i.description)) for i in dataset.identifications)
    answers = collections.Counter(
        (i.environment, d.referent, frozenset(i.selected)) for i, d in parsed if not d.is_relational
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
