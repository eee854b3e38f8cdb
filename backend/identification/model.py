"""The discriminative identification model (paper section III, equations 1-10).

P(o | D; E) = softmax_o( sum_{s in D} phi_s(o; E)^T beta_s ), trained by minimising

    objective(beta) = (1 / N) sum_{identifications} KL(p || q)  +  (l2 / 2) ||beta||^2

where N is the number of identifications (the paper's summed loss divided by N, so that solver
tolerances do not depend on the data size). Its gradient and Hessian are the paper's
J = sum Phi (q - p) and H = sum Phi (diag q - q q^T) Phi^T, scaled the same way.

Identifications of the same (environment, description) share q, so
sum_a KL(p_a || q) = sum_a sum_o p_a log p_a - sum_o (sum_a p_a(o)) log q(o): the fit works on
unique pairs with summed targets and counts. Rows of the design matrix are (pair, object); a
sparse matrix Phi (rows x parameters) holds phi_s(o; E) in the columns of the symbols of the
pair's description, and per-pair softmax normalisers are segment sums over contiguous rows.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import hashlib
import itertools
import json
import math
import operator
import time
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.sparse as sp
from scipy.special import xlogy
from threadpoolctl import ThreadpoolController

from backend.identification.dataset import TARGET_FLOOR, Dataset, selected_mass
from backend.identification.environment import (
    EMPTY_ENVIRONMENT,
    Environment,
    InvalidEnvironmentError,
)
from backend.identification.features import FEATURE_GROUPS, group_features_many
from backend.identification.lexicon import (
    DescriptionError,
    Lexicon,
    LexiconError,
    lexicon_from_mapping,
    load_lexicon,
)
from backend.identification.options import ASSOCIATIONS, SOLVERS
from backend.identification.relations import (
    PAIR_GROUPS,
    RelationalPart,
    RelationLayout,
    compile_relational,
    expected_pair_features,
    fallback_groups,
    missing_columns,
    pair_features,
    usable_groups,
)

MODEL_FORMAT = "deixis.identification-model"
MODEL_FORMAT_VERSION = 1
#: Checksummed content keys that only some model files have (relations, the 2D fallback).
_OPTIONAL_CONTENT = ("lexicon_relations", "relations", "relation_fallback")
DEFAULT_MAX_ITER = {"newton": 100, "bfgs": 5000, "lbfgs": 5000}
#: Fixed-point rounds of a relational fit (landmark distribution frozen within a round).
MAX_RELATION_ROUNDS = 6
RELATION_ROUND_TOL = 1e-5


class NotFittedError(ValueError, AttributeError):
    """The model is used before :meth:`IdentificationModel.fit` (or :meth:`load`)."""


class ModelFileError(ValueError):
    """A model file is unreadable, corrupted or was written by an incompatible version."""


# ----------------------------------------------------------------------------- feature layout


@dataclass(frozen=True)
class FeatureLayout:
    """Which feature columns each symbol's parameters multiply.

    ``groups`` are the feature groups computed per environment, concatenated into one matrix
    of ``n_features`` columns. Parameter k belongs to symbol ``param_symbol[k]`` and multiplies
    feature column ``param_column[k]``; a symbol's parameters are contiguous.
    """

    symbols: tuple[str, ...]
    symbol_groups: tuple[tuple[str, ...], ...]
    groups: tuple[str, ...]
    param_symbol: np.ndarray
    param_column: np.ndarray
    symbol_offset: np.ndarray  # (n_symbols + 1,) start of each symbol's parameters
    #: relation parameters, after the unary ones (None: the model has no relations)
    relation_layout: RelationLayout | None = None
    #: the 2D fallback of the relations whose 3D groups replaced 2D ones (None: no such relation)
    fallback_layout: RelationLayout | None = None

    @classmethod
    def build(cls, symbols: Sequence[str], symbol_groups: Sequence[Sequence[str]]) -> FeatureLayout:
        """The layout for ``symbols`` grounded in ``symbol_groups`` (one tuple per symbol)."""
        used = {g for gs in symbol_groups for g in gs}
        groups = tuple(g for g in FEATURE_GROUPS if g in used)
        group_start = np.cumsum([0] + [FEATURE_GROUPS[g].size for g in groups])
        start = {g: int(group_start[i]) for i, g in enumerate(groups)}
        param_symbol: list[int] = []
        param_column: list[int] = []
        for s, gs in enumerate(symbol_groups):
            for g in gs:
                cols = range(start[g], start[g] + FEATURE_GROUPS[g].size)
                param_column.extend(cols)
                param_symbol.extend([s] * len(cols))
        counts = np.bincount(np.asarray(param_symbol, dtype=np.int64), minlength=len(symbols))
        return cls(
            symbols=tuple(symbols),
            symbol_groups=tuple(tuple(g) for g in symbol_groups),
            groups=groups,
            param_symbol=np.asarray(param_symbol, dtype=np.int64),
            param_column=np.asarray(param_column, dtype=np.int64),
            symbol_offset=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        )

    @property
    def n_params(self) -> int:
        """Number of parameters."""
        return int(self.param_symbol.size)

    @property
    def n_features(self) -> int:
        """Number of feature columns of :meth:`features`."""
        return sum(FEATURE_GROUPS[g].size for g in self.groups)

    def features(self, env: Environment) -> np.ndarray:
        """The concatenated group features of ``env``, shape (n_objects, n_features)."""
        self._check(env)
        return np.column_stack([FEATURE_GROUPS[g].compute(env) for g in self.groups])

    def features_many(self, envs: Sequence[Environment]) -> np.ndarray:
        """:meth:`features` of several environments at once, rows stacked in order."""
        for env in envs:
            self._check(env)
        if not envs:
            return np.zeros((0, self.n_features))
        return group_features_many(envs, self.groups)

    def _check(self, env: Environment) -> None:
        if env.n_objects == 0:
            raise InvalidEnvironmentError(f"{env.name}: {EMPTY_ENVIRONMENT}")
        missing = [g for g in self.groups for r in FEATURE_GROUPS[g].requires if not env.has(r)]
        if missing:
            raise InvalidEnvironmentError(
                f"{env.name}: lacks the raw features of feature group(s) "
                f"{', '.join(sorted(set(missing)))} "
                f"that the model uses; present: {', '.join(env.feature_names)}"
            )

    def feature_maps(self) -> dict[str, list[dict[str, str]]]:
        """Each symbol's parameters as (group, feature name), JSON-ready."""
        names = [(g, out) for g in self.groups for out in FEATURE_GROUPS[g].outputs]
        return {
            s: [
                {"group": names[c][0], "feature": names[c][1]}
                for c in self.param_column[self.symbol_offset[i] : self.symbol_offset[i + 1]]
            ]
            for i, s in enumerate(self.symbols)
        }

    def weight_matrix(self, coef: np.ndarray) -> np.ndarray:
        """Parameters as a (n_features, n_symbols) matrix W: scores = F @ W[:, symbols].sum(1)."""
        w = np.zeros((self.n_features, len(self.symbols)))
        np.add.at(w, (self.param_column, self.param_symbol), coef)
        return w


def _ragged_arange(lengths: np.ndarray) -> np.ndarray:
    """Concatenation of arange(n) for every n in ``lengths``."""
    lengths = np.asarray(lengths, dtype=np.int64)
    total = int(lengths.sum())
    starts = np.cumsum(lengths) - lengths
    return np.arange(total, dtype=np.int64) - np.repeat(starts, lengths)


# ----------------------------------------------------------------------------- design


@dataclass
class Design:
    """The training data compiled for one feature layout: unique (environment, description) pairs.

    Rows are (pair, object), contiguous per pair. ``target_sum`` is sum_a p_a(o) over the pair's
    identifications, ``selected_count`` how many of them selected the object, ``count`` the number
    of identifications per pair and ``neg_entropy`` sum_a sum_o p_a log p_a per pair.
    """

    phi: sp.csr_matrix  # (n_rows, n_params)
    pair_start: np.ndarray  # (n_pairs + 1,)
    row_pair: np.ndarray  # (n_rows,)
    row_object: np.ndarray  # (n_rows,) object index within its environment
    target_sum: np.ndarray  # (n_rows,)
    selected_count: np.ndarray  # (n_rows,)
    count: np.ndarray  # (n_pairs,)
    neg_entropy: np.ndarray  # (n_pairs,)
    pair_environment: np.ndarray  # (n_pairs,) index into environment_names
    pair_description: list[tuple[str, ...]]
    environment_names: tuple[str, ...]
    #: the relational pairs (landmark rows and pairwise features); None without relations
    relational: RelationalPart | None = None
    #: per pair: (relation, sorted landmark symbols), or None for a plain description
    pair_relation: list[tuple[str, tuple[str, ...]] | None] | None = None
    #: the relational pairs under the layout's ``fallback_layout`` (None without one)
    fallback: RelationalPart | None = None

    @property
    def n_pairs(self) -> int:
        """Number of unique (environment, description) pairs."""
        return int(self.count.size)

    @property
    def n_identifications(self) -> int:
        """Number of identifications."""
        return int(self.count.sum())

    def segment_matrix(self) -> sp.csr_matrix:
        """The (n_pairs, n_rows) indicator of which rows belong to which pair."""
        n_rows = self.row_pair.size
        return sp.csr_matrix(
            (np.ones(n_rows), np.arange(n_rows), self.pair_start), shape=(self.n_pairs, n_rows)
        )

    def subset(self, pair_mask: np.ndarray) -> Design:
        """The design restricted to the pairs where ``pair_mask`` is true."""
        pairs = np.flatnonzero(pair_mask)
        lengths = np.diff(self.pair_start)[pairs]
        rows = np.repeat(self.pair_start[pairs], lengths) + _ragged_arange(lengths)
        return Design(
            phi=self.phi[rows],
            pair_start=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
            row_pair=np.repeat(np.arange(pairs.size), lengths),
            row_object=self.row_object[rows],
            target_sum=self.target_sum[rows],
            selected_count=self.selected_count[rows],
            count=self.count[pairs],
            neg_entropy=self.neg_entropy[pairs],
            pair_environment=self.pair_environment[pairs],
            pair_description=[self.pair_description[i] for i in pairs],
            environment_names=self.environment_names,
            relational=self._relational_subset(self.relational, pairs),
            pair_relation=(
                [self.pair_relation[i] for i in pairs] if self.pair_relation is not None else None
            ),
            fallback=self._relational_subset(self.fallback, pairs),
        )

    def _relational_subset(
        self, part: RelationalPart | None, pairs: np.ndarray
    ) -> RelationalPart | None:
        if part is None:
            return None
        mask = np.zeros(self.n_pairs, dtype=bool)
        mask[pairs] = True
        return part.subset(mask)


_ANSWER = operator.attrgetter("environment", "description", "selected")


@dataclass
class _Answers:
    """Distinct answers (environment, description, selection), each with its multiplicity."""

    pair: np.ndarray  # (n_answers,) index of the answer's (environment, description) pair
    weight: np.ndarray  # (n_answers,) how many identifications gave this answer
    n_selected: np.ndarray  # (n_answers,) number of distinct objects selected
    selected_object: np.ndarray  # (sum n_selected,) object indices within the environment
    pair_environment: np.ndarray  # (n_pairs,)
    pair_description: list[tuple[str, ...]]  # (n_pairs,) sorted (referent) symbols
    pair_relation: list[tuple[str, tuple[str, ...]] | None]  # (relation, sorted landmark)


def _group_answers(dataset: Dataset, lexicon: Lexicon, env_names: tuple[str, ...]) -> _Answers:
    """Count identical answers once (in C) and index them by pair and object."""
    env_index = {n: i for i, n in enumerate(env_names)}
    object_index = {
        n: {o: j for j, o in enumerate(e.object_ids)} for n, e in dataset.environments.items()
    }
    parsed: dict[tuple[str, ...], tuple[str, ...]] = {}
    relation_of: dict[tuple[str, ...], tuple[str, tuple[str, ...]]] = {}
    pair_of: dict[tuple[int, tuple[str, ...]], int] = {}
    raw_pair: dict[tuple[str, tuple[str, ...]], int] = {}  # before parsing, for speed
    chosen_of: dict[tuple[str, tuple[str, ...]], tuple[int, ...]] = {}
    answers = collections.Counter(map(_ANSWER, dataset.identifications))
    answer_pair: list[int] = []
    answer_chosen: list[tuple[int, ...]] = []
    for env_name, description, selected in answers:
        i = raw_pair.get((env_name, description))
        if i is None:
            desc = parsed.get(description)
            if desc is None:
                structured = lexicon.parse_description(description)
                desc = parsed[description] = structured.key()
                if structured.relation is not None:
                    landmark = tuple(sorted(structured.landmark))
                    relation_of[desc] = (structured.relation, landmark)
            i = pair_of.setdefault((env_index[env_name], desc), len(pair_of))
            raw_pair[(env_name, description)] = i
        answer_pair.append(i)
        chosen = chosen_of.get((env_name, selected))
        if chosen is None:
            lookup = object_index[env_name]
            chosen = tuple(sorted({lookup[o] for o in selected}))
            chosen_of[(env_name, selected)] = chosen
        answer_chosen.append(chosen)
    n_selected = np.fromiter(map(len, answer_chosen), dtype=np.int64, count=len(answer_chosen))
    pair_environment = np.empty(len(pair_of), dtype=np.int64)
    pair_description: list[tuple[str, ...]] = [()] * len(pair_of)
    pair_relation: list[tuple[str, tuple[str, ...]] | None] = [None] * len(pair_of)
    for (e, desc), i in pair_of.items():
        pair_environment[i] = e
        relation = relation_of.get(desc)
        pair_relation[i] = relation
        pair_description[i] = desc[: desc.index(relation[0])] if relation else desc
    return _Answers(
        pair=np.asarray(answer_pair, dtype=np.int64),
        weight=np.fromiter(answers.values(), dtype=np.float64, count=len(answers)),
        n_selected=n_selected,
        selected_object=np.fromiter(
            itertools.chain.from_iterable(answer_chosen),
            dtype=np.int64,
            count=int(n_selected.sum()),
        ),
        pair_environment=pair_environment,
        pair_description=pair_description,
        pair_relation=pair_relation,
    )


def compile_design(
    dataset: Dataset, layout: FeatureLayout, lexicon: Lexicon, floor: float = TARGET_FLOOR
) -> Design:
    """Group ``dataset`` into unique pairs and build the sparse design matrix for ``layout``."""
    env_names = tuple(dataset.environments)
    envs = [dataset.environments[n] for n in env_names]
    answers = _group_answers(dataset, lexicon, env_names)
    n_pairs = len(answers.pair_description)
    lengths = np.array([e.n_objects for e in envs], dtype=np.int64)[answers.pair_environment]
    pair_start = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    row_pair = np.repeat(np.arange(n_pairs), lengths)
    count = np.bincount(answers.pair, weights=answers.weight, minlength=n_pairs)
    target_sum, selected_count, neg_entropy = _summed_targets(
        answers, lengths, pair_start, count[row_pair], floor
    )
    symbol_index = {s: i for i, s in enumerate(layout.symbols)}
    return Design(
        phi=_design_matrix(
            layout,
            envs,
            answers.pair_environment,
            answers.pair_description,
            pair_start,
            symbol_index,
        ),
        pair_start=pair_start,
        row_pair=row_pair,
        row_object=_ragged_arange(lengths),
        target_sum=target_sum,
        selected_count=selected_count,
        count=count,
        neg_entropy=neg_entropy,
        pair_environment=answers.pair_environment,
        pair_description=answers.pair_description,
        environment_names=env_names,
        relational=_relational_part(layout, envs, answers, symbol_index),
        pair_relation=answers.pair_relation,
        fallback=_fallback_part(layout, envs, answers, symbol_index),
    )


def _relational_part(
    layout: FeatureLayout,
    envs: list[Environment],
    answers: _Answers,
    symbol_index: dict[str, int],
) -> RelationalPart | None:
    """The relational pairs' landmark rows and pairwise features (None if there are none)."""
    used = {r[0] for r in answers.pair_relation if r is not None}
    if not used:
        return None
    rl = layout.relation_layout
    missing = sorted(used - set(rl.relations if rl is not None else ()))
    if missing or rl is None:
        raise ValueError(
            f"the layout has no parameters for relation(s) {', '.join(missing)}; "
            "build it with IdentificationModel.layout_for(dataset)"
        )

    return compile_relational(
        envs,
        answers.pair_environment,
        answers.pair_relation,
        rl,
        _landmark_phi(layout, envs, symbol_index),
    )


def _fallback_part(
    layout: FeatureLayout,
    envs: list[Environment],
    answers: _Answers,
    symbol_index: dict[str, int],
) -> RelationalPart | None:
    """The relational pairs of the relations with a 2D fallback, under the fallback groups."""
    fl = layout.fallback_layout
    if fl is None:
        return None
    pair_relation = [
        r if r is not None and r[0] in fl.relations else None for r in answers.pair_relation
    ]
    return compile_relational(
        envs, answers.pair_environment, pair_relation, fl, _landmark_phi(layout, envs, symbol_index)
    )


def _landmark_phi(
    layout: FeatureLayout, envs: list[Environment], symbol_index: dict[str, int]
) -> Any:
    """The unary design rows of (environment, landmark description) pairs."""

    def landmark_phi(env_index: np.ndarray, landmarks: list[tuple[str, ...]]) -> sp.csr_matrix:
        n = np.array([envs[e].n_objects for e in env_index], dtype=np.int64)
        start = np.concatenate([[0], np.cumsum(n)]).astype(np.int64)
        return _design_matrix(layout, envs, env_index, landmarks, start, symbol_index)

    return landmark_phi


def _summed_targets(
    answers: _Answers,
    lengths: np.ndarray,
    pair_start: np.ndarray,
    row_count: np.ndarray,
    floor: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row: sum_a p_a(o) and how many selected it; per pair: sum_a sum_o p_a log p_a.

    Every identification puts ``floor`` on every object plus (selected_mass - floor) on each
    object it selected (:func:`dataset.selected_mass` is the one formula), weighted by how often
    the answer was given.
    """
    n_rows, n_pairs = int(pair_start[-1]), lengths.size
    k = answers.n_selected.astype(np.float64)
    n_obj = lengths[answers.pair].astype(np.float64)
    mass = selected_mass(n_obj, k, floor)
    owner = np.repeat(np.arange(k.size), answers.n_selected)  # answer of each selected object
    rows = pair_start[answers.pair[owner]] + answers.selected_object
    weight = answers.weight[owner]
    target_sum = row_count * floor
    target_sum += np.bincount(rows, weights=(mass[owner] - floor) * weight, minlength=n_rows)
    selected_count = np.bincount(rows, weights=weight, minlength=n_rows)
    per_answer = xlogy(k * mass, mass) + xlogy((n_obj - k) * floor, floor)
    neg_entropy = np.bincount(answers.pair, weights=per_answer * answers.weight, minlength=n_pairs)
    return target_sum, selected_count, neg_entropy


def _design_matrix(
    layout: FeatureLayout,
    envs: list[Environment],
    pair_environment: np.ndarray,
    pair_description: list[tuple[str, ...]],
    pair_start: np.ndarray,
    symbol_index: dict[str, int],
) -> sp.csr_matrix:
    """Phi with one row per (pair, object): phi_s(o; E) in the parameter columns of s in D."""
    env_offset = np.concatenate([[0], np.cumsum([e.n_objects for e in envs])]).astype(np.int64)
    all_features = layout.features_many(envs)
    n_rows, n_params = int(pair_start[-1]), layout.n_params
    # One term per (pair, symbol of its description).
    term_pair = np.repeat(
        np.arange(len(pair_description)), [len(d) for d in pair_description]
    ).astype(np.int64)
    term_symbol = np.fromiter(
        (symbol_index[s] for d in pair_description for s in d), dtype=np.int64, count=term_pair.size
    )
    # Expand each term over the pair's objects ...
    n_obj = np.diff(pair_start)[term_pair]
    obj = _ragged_arange(n_obj)
    t_row = np.repeat(pair_start[term_pair], n_obj) + obj
    t_global_obj = np.repeat(env_offset[pair_environment[term_pair]], n_obj) + obj
    t_symbol = np.repeat(term_symbol, n_obj)
    # ... and over the symbol's parameters.
    n_par = np.diff(layout.symbol_offset)[t_symbol]
    col = np.repeat(layout.symbol_offset[t_symbol], n_par) + _ragged_arange(n_par)
    row = np.repeat(t_row, n_par)
    values = all_features[np.repeat(t_global_obj, n_par), layout.param_column[col]]
    phi = sp.csr_matrix((values, (row, col)), shape=(n_rows, n_params))
    phi.sum_duplicates()
    return phi


# ----------------------------------------------------------------------------- loss


class Objective:
    """Mean KL loss, gradient and Hessian of a :class:`Design` (plus L2), fully vectorised."""

    def __init__(
        self,
        design: Design,
        l2: float = 0.0,
        landmark_beta: np.ndarray | None = None,
        offset: np.ndarray | None = None,
    ) -> None:
        """``landmark_beta`` freezes the landmark distributions of relational pairs at those
        unary parameters (the relation columns become fixed features, so loss, gradient and
        Hessian are exact); without it a relational design is scored with the landmark of the
        parameters given (prediction only: :meth:`log_q` and :meth:`loss`). ``offset`` is a
        fixed score per row added to ``phi @ beta`` (the frozen unary part of a fallback fit)."""
        self.n_unary = design.phi.shape[1]
        self._offset = offset
        self._live_relations = design.relational is not None and landmark_beta is None
        if design.relational is not None and landmark_beta is not None:
            design = dataclasses.replace(design, phi=self._with_relations(design, landmark_beta))
        self.design = design
        self.l2 = float(l2)
        self.n = max(design.n_identifications, 1)
        self._phi_t = design.phi.T.tocsr()
        self._segments = design.segment_matrix()
        self._row_count = design.count[design.row_pair]
        self._constant = float(design.neg_entropy.sum())
        self._starts = design.pair_start[:-1]
        self._hess: _HessianStructure | None = None

    @staticmethod
    def _with_relations(design: Design, beta: np.ndarray) -> sp.csr_matrix:
        """The design matrix with the relation columns at the landmark of unary ``beta``."""
        assert design.relational is not None
        n_unary = design.phi.shape[1]
        block = design.relational.block(beta[:n_unary], design.pair_start, design.phi.shape[0])
        return sp.hstack([design.phi, block], format="csr")

    def _require_frozen(self) -> None:
        if self._live_relations:
            raise ValueError(
                "gradients of a relational design need frozen landmarks: "
                "Objective(design, l2, landmark_beta=beta)"
            )

    def log_q(self, beta: np.ndarray) -> np.ndarray:
        """log q for every row (per-pair log-softmax of the scores)."""
        d = self.design
        phi = self._with_relations(d, beta) if self._live_relations else d.phi
        # Relation parameters beyond the design's columns have no effect on pairs that use no
        # relation (e.g. a held-out fold without relational descriptions).
        scores = phi @ beta[: phi.shape[1]]
        if self._offset is not None:
            scores = scores + self._offset
        if scores.size == 0:
            return scores
        shifted = scores - np.maximum.reduceat(scores, self._starts)[d.row_pair]
        log_z = np.log(self._segments @ np.exp(shifted))
        return shifted - log_z[d.row_pair]

    def loss(self, beta: np.ndarray) -> float:
        """The objective value."""
        log_q = self.log_q(beta)
        kl = self._constant - float(self.design.target_sum @ log_q)
        return kl / self.n + 0.5 * self.l2 * float(beta @ beta)

    def loss_grad(self, beta: np.ndarray) -> tuple[float, np.ndarray]:
        """The objective and its gradient (1/N) sum Phi (q - p) + l2 beta."""
        self._require_frozen()
        log_q = self.log_q(beta)
        q = np.exp(log_q)
        kl = self._constant - float(self.design.target_sum @ log_q)
        grad = self._phi_t @ (self._row_count * q - self.design.target_sum)
        return kl / self.n + 0.5 * self.l2 * float(beta @ beta), grad / self.n + self.l2 * beta

    def hessian(self, beta: np.ndarray) -> np.ndarray:
        """(1/N) sum Phi (diag q - q q^T) Phi^T + l2 I, dense (n_params, n_params).

        Computed as sum_r w_r phi_r phi_r^T - sum_i c_i u_i u_i^T with w_r = c_i q_r and
        u_i = sum_{r in i} q_r phi_r, through precomputed within-row and within-pair outer
        product index structures (built on first use).
        """
        self._require_frozen()
        if self._hess is None:
            self._hess = _HessianStructure(self.design)
        return self._hess.hessian(np.exp(self.log_q(beta)), self._row_count, self.n, self.l2)


def _upper_pairs(group_start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pair (a, b), a <= b, of entries in the same group; groups given by start offsets.

    Pairs come out grouped by group, in group order. Groups of equal size share one template
    of within-group pairs, broadcast over all of them (few distinct sizes occur).
    """
    sizes = np.diff(group_start)
    n_pairs = sizes * (sizes + 1) // 2
    pair_start = np.concatenate([[0], np.cumsum(n_pairs)]).astype(np.int64)
    a = np.empty(int(pair_start[-1]), dtype=np.int64)
    b = np.empty_like(a)
    for size in np.unique(sizes):
        if size == 0:
            continue
        first, second = np.triu_indices(int(size))
        groups = np.flatnonzero(sizes == size)
        where = pair_start[groups][:, None] + np.arange(first.size)
        a[where] = group_start[groups][:, None] + first
        b[where] = group_start[groups][:, None] + second
    return a, b


class _HessianStructure:
    """Index arrays that reduce the Hessian to two weighted bincounts (upper triangle only).

    H = sum_r w_r phi_r phi_r^T - sum_i c_i u_i u_i^T with w_r = c_i q_r and
    u_i = sum_{r in i} q_r phi_r. Entries of u_i live in "slots", one per (pair, column).
    """

    def __init__(self, design: Design) -> None:
        phi = design.phi
        self.k = k = phi.shape[1]
        indptr = phi.indptr.astype(np.int64)
        cols = phi.indices.astype(np.int64)
        entry_row = np.repeat(np.arange(phi.shape[0]), np.diff(indptr))
        a, b = _upper_pairs(indptr)
        # Row outer products as a (k*k, n_rows) CSC matrix: the pairs come out ordered by row,
        # so the CSC arrays are built directly, without a sort.
        row_nnz = np.diff(indptr)
        outer_start = np.concatenate([[0], np.cumsum(row_nnz * (row_nnz + 1) // 2)])
        self.row_outer = sp.csc_matrix(
            (phi.data[a] * phi.data[b], (cols[a] * k + cols[b]).astype(np.int32), outer_start),
            shape=(k * k, phi.shape[0]),
        )
        self.entry_row, self.entry_value = entry_row, phi.data
        slot_pair, slot_col, self.entry_slot = _slots(design, indptr, cols, entry_row)
        self.n_slots = int(slot_pair.size)
        slot_start = np.searchsorted(slot_pair, np.arange(design.n_pairs + 1))
        self.slot_a, self.slot_b = _upper_pairs(slot_start)
        self.slot_flat = (slot_col[self.slot_a] * k + slot_col[self.slot_b]).astype(np.int32)
        self.slot_count = design.count[slot_pair[self.slot_a]]

    def hessian(self, q: np.ndarray, row_count: np.ndarray, n: int, l2: float) -> np.ndarray:
        """The Hessian at row probabilities ``q``."""
        k = self.k
        first = self.row_outer @ (row_count * q)
        u = np.bincount(
            self.entry_slot, weights=q[self.entry_row] * self.entry_value, minlength=self.n_slots
        )
        second = np.bincount(
            self.slot_flat,
            weights=self.slot_count * u[self.slot_a] * u[self.slot_b],
            minlength=k * k,
        )
        upper = ((first - second) / n).reshape(k, k)
        h = upper + upper.T
        h[np.diag_indices(k)] = np.diag(upper) + l2
        return h


def _slots(
    design: Design, indptr: np.ndarray, cols: np.ndarray, entry_row: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pair, column) slots sorted by pair, and each entry's slot.

    Fast path: every row of a pair has the first row's column pattern (true for designs from
    :func:`compile_design`, which keeps explicit zeros); otherwise fall back to np.unique.
    """
    k = design.phi.shape[1]
    row_nnz = np.diff(indptr)
    first_row = design.pair_start[:-1]
    first_row_of = first_row[design.row_pair]
    position = np.arange(cols.size) - indptr[entry_row]
    same_size = np.array_equal(row_nnz, row_nnz[first_row_of])
    if same_size and np.array_equal(cols, cols[indptr[first_row_of[entry_row]] + position]):
        pair_nnz = row_nnz[first_row]
        slot_start = np.concatenate([[0], np.cumsum(pair_nnz)]).astype(np.int64)
        entry_pair = design.row_pair[entry_row]
        entry_slot = slot_start[entry_pair] + position
        first_entries = indptr[first_row]
        slot_pair = np.repeat(np.arange(design.n_pairs), pair_nnz)
        slot_col = cols[np.repeat(first_entries, pair_nnz) + _ragged_arange(pair_nnz)]
        return slot_pair, slot_col, entry_slot
    key = design.row_pair[entry_row] * k + cols
    slot_key, entry_slot = np.unique(key, return_inverse=True)
    return slot_key // k, slot_key % k, entry_slot


@dataclass
class FitResult:
    """What a solver returns."""

    beta: np.ndarray
    loss: float
    n_iter: int
    converged: bool
    message: str


def _newton(objective: Objective, beta0: np.ndarray, tol: float, max_iter: int) -> FitResult:
    """Newton's method with the analytic Hessian and a backtracking (Armijo) line search."""
    beta = beta0.copy()
    loss, grad = objective.loss_grad(beta)
    for iteration in range(max_iter):
        if float(np.max(np.abs(grad), initial=0.0)) < tol:
            return FitResult(beta, loss, iteration, True, "gradient below tolerance")
        step = _newton_step(objective.hessian(beta), grad)
        slope = float(grad @ step)
        t = 1.0
        new_grad: np.ndarray | None
        new_loss, new_grad = objective.loss_grad(beta + step)  # the full step is usually taken
        while not new_loss <= loss + 1e-4 * t * slope:
            t *= 0.5
            if t < 1e-10:
                return FitResult(beta, loss, iteration, False, "line search failed")
            new_loss = objective.loss(beta + t * step)
            new_grad = None
        beta = beta + t * step
        loss, grad = (new_loss, new_grad) if new_grad is not None else objective.loss_grad(beta)
    converged = float(np.max(np.abs(grad), initial=0.0)) < tol
    return FitResult(beta, loss, max_iter, converged, "maximum number of iterations reached")


def _newton_step(hessian: np.ndarray, grad: np.ndarray) -> np.ndarray:
    """Solve H d = -g by Cholesky, adding damping where H is singular (unused parameters)."""
    damping = 0.0
    scale = max(float(np.max(np.abs(np.diag(hessian)), initial=0.0)), 1e-12)
    for _ in range(12):
        try:
            factor = scipy.linalg.cho_factor(
                hessian + damping * np.eye(hessian.shape[0]), check_finite=False
            )
            return -scipy.linalg.cho_solve(factor, grad, check_finite=False)
        except np.linalg.LinAlgError:
            damping = scale * 1e-10 if damping == 0.0 else damping * 100.0
    return -grad


def _scipy(
    objective: Objective, beta0: np.ndarray, method: str, tol: float, max_iter: int
) -> FitResult:
    options = {"maxiter": max_iter, "gtol": tol}
    result = scipy.optimize.minimize(
        objective.loss_grad, beta0, jac=True, method=method, options=options
    )
    return FitResult(
        np.asarray(result.x),
        float(result.fun),
        int(result.nit),
        bool(result.success),
        str(result.message),
    )


@functools.cache
def _blas_controller() -> ThreadpoolController:
    """One controller for the process (inspecting the loaded libraries costs milliseconds)."""
    return ThreadpoolController()


def solve(objective: Objective, solver: str, tol: float, max_iter: int) -> FitResult:
    """Minimise ``objective`` from beta = 0 with ``solver`` (one of :data:`SOLVERS`)."""
    beta0 = np.zeros(objective.design.phi.shape[1])
    with _blas_controller().limit(limits=1, user_api="blas"):
        if solver == "newton":
            return _newton(objective, beta0, tol, max_iter)
        if solver == "bfgs":
            return _scipy(objective, beta0, "BFGS", tol, max_iter)
        if solver == "lbfgs":
            return _scipy(objective, beta0, "L-BFGS-B", tol, max_iter)
    raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")


# ----------------------------------------------------------------------------- model


class IdentificationModel:
    """P(o | D; E) ∝ exp(sum_{s in D} phi_s(o; E)^T beta_s), scikit-learn style.

    Parameters
    ----------
    lexicon : Lexicon or None
        Symbols and their feature groups; None loads the bundled paper lexicon at fit time.
    association : {"manual", "full"}
        "manual": each symbol uses its lexicon feature group (the paper). "full": every symbol
        uses every feature group available in all training environments (the paper's "general
        setting"; pair it with ``l2`` > 0).
    l2 : float
        Strength of the penalty (l2 / 2) ||beta||^2 added to the mean KL per identification.
    solver : {"newton", "bfgs", "lbfgs"}
        Newton with the analytic Hessian and line search, scipy BFGS (the paper's choice), or
        scipy L-BFGS-B.
    tol : float
        Stop when the largest gradient component is below ``tol``.
    max_iter : int or None
        Iteration limit of the solver; None: 100 for Newton, 5000 for BFGS and L-BFGS-B.
    target_floor : float
        Mass of unselected objects in the target distributions (0.005 in the paper).

    Attributes (set by :meth:`fit`)
    ----------
    coef_ : ndarray (n_params,)        all parameters; per symbol in :attr:`coef_by_symbol_`
    lexicon_ : Lexicon                 the lexicon the model was trained with
    symbol_groups_ : dict[str, tuple]  each symbol's feature groups
    n_iter_, converged_, training_loss_, n_identifications_, n_pairs_, symbol_counts_,
    fit_seconds_, solver_message_, version_ (content hash of the parameters and feature maps)
    """

    def __init__(
        self,
        lexicon: Lexicon | None = None,
        association: str = "manual",
        l2: float = 0.0,
        solver: str = "newton",
        tol: float = 1e-6,
        max_iter: int | None = None,
        target_floor: float = TARGET_FLOOR,
    ) -> None:
        self.lexicon = lexicon
        self.association = association
        self.l2 = l2
        self.solver = solver
        self.tol = tol
        self.max_iter = max_iter
        self.target_floor = target_floor

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"IdentificationModel({params})"

    # -- hyperparameters

    def get_params(self) -> dict[str, Any]:
        """The hyperparameters (without the lexicon)."""
        return {
            "association": self.association,
            "l2": self.l2,
            "solver": self.solver,
            "tol": self.tol,
            "max_iter": self.max_iter,
            "target_floor": self.target_floor,
        }

    def _check_params(self) -> None:
        if self.association not in ASSOCIATIONS:
            raise ValueError(
                f"association must be one of {', '.join(ASSOCIATIONS)}, got {self.association!r}"
            )
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}")
        if not (isinstance(self.l2, int | float) and math.isfinite(self.l2) and self.l2 >= 0):
            raise ValueError(f"l2 must be a finite number >= 0, got {self.l2!r}")
        if not (self.tol > 0):
            raise ValueError(f"tol must be > 0, got {self.tol!r}")
        if self.max_iter is not None and not (
            isinstance(self.max_iter, int) and self.max_iter >= 1
        ):
            raise ValueError(f"max_iter must be an integer >= 1, got {self.max_iter!r}")
        if not (0 <= self.target_floor < 1):
            raise ValueError(f"target_floor must be in [0, 1), got {self.target_floor!r}")

    def layout_for(self, dataset: Dataset) -> FeatureLayout:
        """The feature layout the hyperparameters give on ``dataset``."""
        self._check_params()
        lexicon = self.lexicon if self.lexicon is not None else load_lexicon()
        if self.association == "manual":
            groups: list[tuple[str, ...]] = [lexicon.groups_of(s) for s in lexicon.symbols]
        else:
            available = tuple(
                g
                for g, fg in FEATURE_GROUPS.items()
                if dataset.environments
                and all(all(e.has(r) for r in fg.requires) for e in dataset.environments.values())
            )
            groups = [available] * len(lexicon.symbols)
        layout = FeatureLayout.build(lexicon.symbols, groups)
        relation_layout = _relation_layout(lexicon, dataset)
        return dataclasses.replace(
            layout,
            relation_layout=relation_layout,
            fallback_layout=_fallback_layout(lexicon, dataset, relation_layout),
        )

    # -- fitting

    def fit(self, dataset: Dataset) -> IdentificationModel:
        """Fit the parameters to ``dataset``'s identifications; returns self."""
        if len(dataset) == 0:
            raise ValueError("the dataset has no identifications to train on")
        layout = self.layout_for(dataset)
        lexicon = self.lexicon if self.lexicon is not None else load_lexicon()
        start = time.perf_counter()
        design = compile_design(dataset, layout, lexicon, self.target_floor)
        self.fit_design(design, layout, lexicon)
        self.fit_seconds_ = time.perf_counter() - start
        return self

    def fit_design(
        self, design: Design, layout: FeatureLayout, lexicon: Lexicon
    ) -> IdentificationModel:
        """Fit to an already compiled design (used by cross-validation); returns self."""
        self._check_params()
        start = time.perf_counter()
        max_iter = self.max_iter or DEFAULT_MAX_ITER[self.solver]
        result = solve(
            Objective(dataclasses.replace(design, relational=None), self.l2),
            self.solver,
            self.tol,
            max_iter,
        )
        self.relation_rounds_ = 0
        if design.relational is not None:
            result = self._fit_relations(design, result, max_iter)
        elif layout.relation_layout is not None:
            result.beta = np.concatenate([result.beta, np.zeros(layout.relation_layout.n_params)])
        fallback = self._fit_fallback(design, layout, result, max_iter)
        self._set_fitted(layout, lexicon, result.beta, fallback)
        self.n_iter_ = result.n_iter
        self.converged_ = result.converged
        self.solver_message_ = result.message
        self.training_loss_ = result.loss
        self.n_identifications_ = design.n_identifications
        self.n_pairs_ = design.n_pairs
        self.symbol_counts_ = _symbol_counts(design, layout.symbols)
        self.fit_seconds_ = time.perf_counter() - start
        return self

    def _fit_relations(self, design: Design, unary: FitResult, max_iter: int) -> FitResult:
        """Fixed-point rounds: freeze the landmark distributions at the current unary
        parameters, fit all parameters (a convex problem), repeat until the landmark
        distributions stop moving."""
        assert design.relational is not None
        n_unary = design.phi.shape[1]
        beta = unary.beta
        landmark = design.relational.landmark_proba(beta)
        result = unary
        for round_ in range(1, MAX_RELATION_ROUNDS + 1):
            objective = Objective(design, self.l2, landmark_beta=beta)
            result = solve(objective, self.solver, self.tol, max_iter)
            beta = result.beta[:n_unary]
            new_landmark = design.relational.landmark_proba(beta)
            change = float(np.max(np.abs(new_landmark - landmark), initial=0.0))
            landmark = new_landmark
            self.relation_rounds_ = round_
            if change < RELATION_ROUND_TOL:
                break
        else:
            result.converged = False
            result.message += "; landmark fixed point not reached"
        # The loss at the landmark of the final parameters.
        result.loss = Objective(design, self.l2).loss(result.beta)
        return result

    def _fit_fallback(
        self, design: Design, layout: FeatureLayout, result: FitResult, max_iter: int
    ) -> np.ndarray | None:
        """gamma of the 2D fallback groups (None without a fallback layout).

        The unary parameters and so the landmark distributions stay at the fitted ones: the
        fallback is the model's own objective minimised over the fallback gamma alone (one
        convex problem, no fixed-point rounds). ``result`` is marked unconverged if it fails.
        """
        fl = layout.fallback_layout
        if fl is None:
            return None
        if design.fallback is None:  # e.g. a fold without those relations: like the primary
            return np.zeros(fl.n_params)
        n_unary = design.phi.shape[1]
        beta = result.beta[:n_unary]
        mask = np.zeros(design.n_pairs, dtype=bool)
        mask[design.fallback.rel_pair] = True
        sub = design.subset(mask)
        assert sub.fallback is not None
        block = sub.fallback.block(beta, sub.pair_start, sub.phi.shape[0])
        # The same l2 as the full objective: (1/N) sum KL + l2/2 |theta|^2 over gamma alone.
        l2 = self.l2 * design.n_identifications / max(sub.n_identifications, 1)
        objective = Objective(
            dataclasses.replace(sub, phi=block, relational=None, fallback=None),
            l2,
            offset=sub.phi @ beta,
        )
        fitted = solve(objective, self.solver, self.tol, max_iter)
        if not fitted.converged:
            result.converged = False
            result.message += f"; 2D fallback: {fitted.message}"
        return fitted.beta

    def _set_fitted(
        self,
        layout: FeatureLayout,
        lexicon: Lexicon,
        beta: np.ndarray,
        fallback: np.ndarray | None = None,
    ) -> None:
        self.layout_ = layout
        # The model reads the relations it has parameters for: any other relation word is an
        # unknown symbol (a clear 422 at the API), not a silent no-op.
        trained = layout.relation_layout.relations if layout.relation_layout is not None else ()
        self.lexicon_ = dataclasses.replace(
            lexicon, relations={r: g for r, g in lexicon.relations.items() if r in trained}
        )
        self.coef_ = np.asarray(beta, dtype=np.float64)
        self.symbol_groups_ = dict(zip(layout.symbols, layout.symbol_groups, strict=True))
        rl = layout.relation_layout
        tail = self.coef_[layout.n_params :]
        self.relation_coef_: dict[str, np.ndarray] = (
            {r: tail[rl.offset[i] : rl.offset[i + 1]] for i, r in enumerate(rl.relations)}
            if rl is not None
            else {}
        )
        self.relation_groups_ = (
            dict(zip(rl.relations, rl.groups, strict=True)) if rl is not None else {}
        )
        fl = layout.fallback_layout
        self.relation_fallback_: dict[str, tuple[tuple[str, ...], np.ndarray]] = (
            {
                r: (fl.groups[i], np.asarray(fallback[fl.offset[i] : fl.offset[i + 1]]))
                for i, r in enumerate(fl.relations)
            }
            if fl is not None and fallback is not None
            else {}
        )
        self._weights = layout.weight_matrix(self.coef_[: layout.n_params])
        self._symbol_column = {s: i for i, s in enumerate(layout.symbols)}
        self._cache: weakref.WeakKeyDictionary[Environment, np.ndarray] = (
            weakref.WeakKeyDictionary()
        )
        self._desc_cache: dict[Any, np.ndarray] = {}
        self.version_ = _content_hash(self._content())[:16]

    @property
    def coef_by_symbol_(self) -> dict[str, np.ndarray]:
        """beta_s for every symbol."""
        self._check_fitted()
        off = self.layout_.symbol_offset
        return {s: self.coef_[off[i] : off[i + 1]] for i, s in enumerate(self.layout_.symbols)}

    def _check_fitted(self) -> None:
        if not hasattr(self, "coef_"):
            raise NotFittedError(
                "this IdentificationModel is not fitted yet; call fit(dataset) or load a model file"
            )

    # -- prediction

    def environment_features(self, environment: Environment) -> np.ndarray:
        """The model's feature matrix of ``environment`` (cached per Environment object)."""
        self._check_fitted()
        feats = self._cache.get(environment)
        if feats is None:
            feats = self.layout_.features(environment)
            feats.setflags(write=False)
            self._cache[environment] = feats
        return feats

    def _description_weights(self, description: str | Sequence[str]) -> np.ndarray:
        key = description if isinstance(description, str) else tuple(description)
        w = self._desc_cache.get(key)
        if w is None:
            symbols = self.lexicon_.parse_description(description).referent
            w = self._symbols_weights(symbols)
            if len(self._desc_cache) < 4096:
                self._desc_cache[key] = w
        return w

    def _symbols_weights(self, symbols: Sequence[str]) -> np.ndarray:
        return self._weights[:, [self._symbol_column[s] for s in symbols]].sum(axis=1)

    def decision_function(
        self, environment: Environment, description: str | Sequence[str]
    ) -> np.ndarray:
        """Scores sum_{s in D} phi_s(o; E)^T beta_s per object (log-probabilities + a constant).

        A relational description adds psibar_r(o)^T gamma_r, the relation features expected
        under the landmark distribution P(l | D_lm) (:mod:`backend.identification.relations`).
        """
        self._check_fitted()
        w = self._description_weights(description)
        scores = self.environment_features(environment) @ w
        structured = self.lexicon_.parse_description(description)
        if structured.relation is not None:
            scores = scores + self._relation_scores(
                environment, structured.relation, structured.landmark
            )
        return scores

    def relation_parameters(
        self, environment: Environment, relation: str
    ) -> tuple[tuple[str, ...], np.ndarray]:
        """The pairwise groups and gamma with which ``relation`` is read on ``environment``: the
        fitted ones, or the 2D fallback (:attr:`relation_fallback_`) when the environment lacks
        their raw columns and has the fallback's.

        Raises :class:`DescriptionError` for a relation without parameters and
        :class:`InvalidEnvironmentError` when neither set of groups can be computed.
        """
        self._check_fitted()
        gamma = self.relation_coef_.get(relation)
        if gamma is None:
            trained = ", ".join(self.relation_coef_) or "none"
            raise DescriptionError(
                f"this model has no parameters for the relation {relation!r} (trained relations: "
                f"{trained}); train it on identifications of descriptions that use it"
            )
        groups = self.relation_groups_[relation]
        missing = missing_columns(environment, groups)
        if not missing:
            return groups, gamma
        fallback = self.relation_fallback_.get(relation)
        if fallback is not None and not missing_columns(environment, fallback[0]):
            return fallback
        raise InvalidEnvironmentError(
            f"{environment.name}: lacks the raw features {', '.join(missing)} that the "
            f"relation {relation!r} uses; present: {', '.join(environment.feature_names)}"
        )

    def readable_relations(self, environment: Environment) -> tuple[str, ...]:
        """The model's relations that :meth:`relation_parameters` can read on ``environment``."""
        self._check_fitted()
        return tuple(
            r
            for r in self.relation_coef_
            if not missing_columns(environment, self.relation_groups_[r])
            or (
                r in self.relation_fallback_
                and not missing_columns(environment, self.relation_fallback_[r][0])
            )
        )

    def _relation_scores(
        self, environment: Environment, relation: str, landmark: Sequence[str]
    ) -> np.ndarray:
        """psibar_r(o)^T gamma_r for every object."""
        groups, gamma = self.relation_parameters(environment, relation)
        lm_scores = self.environment_features(environment) @ self._symbols_weights(landmark)
        p_landmark = np.exp(lm_scores - lm_scores.max())
        p_landmark /= p_landmark.sum()
        psi = pair_features(environment, groups)
        return expected_pair_features(psi, p_landmark) @ gamma

    def predict_proba(
        self, environment: Environment, description: str | Sequence[str]
    ) -> np.ndarray:
        """P(o | D; E) for every object, shape (n_objects,), in the environment's object order.

        Raises :class:`NotFittedError` before fitting, :class:`UnknownSymbolError` for a word
        outside the lexicon and :class:`InvalidEnvironmentError` for an unusable environment.
        """
        scores = self.decision_function(environment, description)
        e = np.exp(scores - scores.max())
        return e / e.sum()

    def explain(
        self, environment: Environment, description: str | Sequence[str]
    ) -> dict[str, np.ndarray]:
        """Each symbol's score contribution phi_s(o; E)^T beta_s per object, shape (n_objects,).

        A relational description adds the relation's term under the relation word, and 0 for
        landmark words not also among the referent words (they act through the relation).
        """
        self._check_fitted()
        structured = self.lexicon_.parse_description(description)
        feats = self.environment_features(environment)
        parts = {s: feats @ self._weights[:, self._symbol_column[s]] for s in structured.referent}
        if structured.relation is not None:
            parts[structured.relation] = self._relation_scores(
                environment, structured.relation, structured.landmark
            )
            # Landmark words act through the relation term; they get an entry (0) so every
            # word of the description has one.
            for s in structured.landmark:
                parts.setdefault(s, np.zeros(environment.n_objects))
        return parts

    # -- persistence

    def _content(self) -> dict[str, Any]:
        content: dict[str, Any] = {
            "lexicon": self.lexicon_.to_dict(),
            "symbol_groups": {s: list(g) for s, g in self.symbol_groups_.items()},
            "feature_maps": self.layout_.feature_maps(),
            "coef": {s: c.tolist() for s, c in self.coef_by_symbol_.items()},
        }
        # Only models whose lexicon has relations carry these keys, so plain models keep
        # their content (and checksum) as before.
        if self.lexicon_.relations:
            rl = self.layout_.relation_layout
            maps = rl.feature_maps() if rl is not None else {}
            content["lexicon_relations"] = self.lexicon_.relations_to_dict()
            content["relations"] = {
                r: {
                    "groups": list(self.relation_groups_[r]),
                    "feature_maps": maps[r],
                    "coef": c.tolist(),
                }
                for r, c in self.relation_coef_.items()
            }
        # Only models with a 2D fallback carry it, so other models keep their checksum.
        if self.relation_fallback_:
            fl = self.layout_.fallback_layout
            fallback_maps = fl.feature_maps() if fl is not None else {}
            content["relation_fallback"] = {
                r: {"groups": list(g), "feature_maps": fallback_maps[r], "coef": c.tolist()}
                for r, (g, c) in self.relation_fallback_.items()
            }
        return content

    def to_dict(self) -> dict[str, Any]:
        """The fitted model as a JSON-ready dict (format version, lexicon, feature maps, parameters,
        training metrics, and a checksum of the content)."""
        self._check_fitted()
        content = self._content()
        return {
            "format": MODEL_FORMAT,
            "format_version": MODEL_FORMAT_VERSION,
            "version": self.version_,
            "hyperparameters": self.get_params(),
            **content,
            "training": {
                "n_identifications": getattr(self, "n_identifications_", None),
                "n_pairs": getattr(self, "n_pairs_", None),
                "n_iter": getattr(self, "n_iter_", None),
                "converged": getattr(self, "converged_", None),
                "loss": getattr(self, "training_loss_", None),
                "fit_seconds": getattr(self, "fit_seconds_", None),
                "symbol_counts": getattr(self, "symbol_counts_", None),
            },
            "checksum": _content_hash(content),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> IdentificationModel:
        """Rebuild a fitted model from :meth:`to_dict`; raises :class:`ModelFileError` if bad."""
        _require(isinstance(data, dict), "a model file must hold a JSON object")
        _require(
            data.get("format") == MODEL_FORMAT,
            f"not a Deixis model file (format {data.get('format')!r})",
        )
        version = data.get("format_version")
        _require(
            version == MODEL_FORMAT_VERSION,
            f"model format version {version!r} is not supported "
            f"(this Deixis reads {MODEL_FORMAT_VERSION}); "
            "retrain with `deixis train`",
        )
        missing = [
            k
            for k in ("lexicon", "symbol_groups", "feature_maps", "coef", "checksum")
            if k not in data
        ]
        _require(not missing, f"model file lacks {', '.join(missing)}")
        content = {k: data[k] for k in ("lexicon", "symbol_groups", "feature_maps", "coef")}
        content.update({k: data[k] for k in _OPTIONAL_CONTENT if k in data})
        _require(
            _content_hash(content) == data["checksum"],
            "model file is corrupted: its checksum does not match its parameters; "
            "retrain or restore it",
        )
        try:
            lexicon = lexicon_from_mapping(
                content["lexicon"],
                source="model file lexicon",
                relations=content.get("lexicon_relations"),
            )
        except LexiconError as exc:
            raise ModelFileError(str(exc)) from None
        groups = content["symbol_groups"]
        _require(
            isinstance(groups, dict) and list(groups) == list(lexicon.symbols),
            "model file's symbol_groups do not match its lexicon",
        )
        unknown = sorted({g for gs in groups.values() for g in gs} - set(FEATURE_GROUPS))
        _require(
            not unknown, f"model uses feature group(s) {', '.join(unknown)} unknown to this version"
        )
        layout = FeatureLayout.build(lexicon.symbols, [tuple(groups[s]) for s in lexicon.symbols])
        _require(
            layout.feature_maps() == content["feature_maps"],
            "model's feature maps differ from this version's feature definitions; "
            "retrain the model",
        )
        coef = content["coef"]
        _require(
            isinstance(coef, dict) and list(coef) == list(lexicon.symbols),
            "coef must list every symbol",
        )
        beta = np.concatenate(
            [np.asarray(coef[s], dtype=np.float64).ravel() for s in lexicon.symbols]
        )
        _require(
            beta.size == layout.n_params and bool(np.all(np.isfinite(beta))),
            "coef has the wrong size or non-finite values",
        )
        layout, gamma = _relations_from_content(content.get("relations"), lexicon, layout)
        fallback_layout, fallback = _fallback_from_content(
            content.get("relation_fallback"), layout.relation_layout
        )
        layout = dataclasses.replace(layout, fallback_layout=fallback_layout)
        beta = np.concatenate([beta, gamma])
        hyper = data.get("hyperparameters", {})
        model = cls(lexicon=lexicon, **{k: hyper[k] for k in cls().get_params() if k in hyper})
        model._set_fitted(layout, lexicon, beta, fallback)
        training = data.get("training") or {}
        for key, attr in (
            ("n_identifications", "n_identifications_"),
            ("n_pairs", "n_pairs_"),
            ("n_iter", "n_iter_"),
            ("converged", "converged_"),
            ("loss", "training_loss_"),
            ("fit_seconds", "fit_seconds_"),
            ("symbol_counts", "symbol_counts_"),
        ):
            if training.get(key) is not None:
                setattr(model, attr, training[key])
        return model

    def save(self, path: str | Path) -> None:
        """Write the model as JSON (atomically: a temporary file renamed into place)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1), encoding="utf-8")
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> IdentificationModel:
        """Read a model JSON file; raises :class:`ModelFileError` naming the file on any problem."""
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ModelFileError(
                f"model file {path} does not exist; train one with `deixis train`"
            ) from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ModelFileError(f"model file {path} is not valid JSON: {exc}") from None
        try:
            return cls.from_dict(data)
        except ModelFileError as exc:
            raise ModelFileError(f"model file {path}: {exc}") from None
        except (TypeError, KeyError, ValueError) as exc:
            raise ModelFileError(f"model file {path} is malformed: {exc}") from None


def _symbol_counts(design: Design, symbols: Sequence[str]) -> dict[str, int]:
    """How many training identifications use each symbol."""
    counts = dict.fromkeys(symbols, 0)
    for description, count in zip(design.pair_description, design.count, strict=True):
        for s in description:
            counts[s] += int(count)
    return counts


def _relation_layout(lexicon: Lexicon, dataset: Dataset) -> RelationLayout | None:
    """Parameters for the relations that ``dataset``'s descriptions use (None if none do)."""
    if not lexicon.relations:
        return None
    words = {w for i in dataset.identifications for w in i.description}
    used = [r for r in lexicon.relations if r in words]
    if not used:
        return None
    envs = list(dataset.environments.values())
    groups = [usable_groups(lexicon.relations[r], envs) for r in used]
    bare = [r for r, g in zip(used, groups, strict=True) if not g]
    if bare:
        raise ValueError(
            f"relation(s) {', '.join(bare)}: no pairwise feature group has its raw features in "
            "every training environment"
        )
    return RelationLayout(tuple(used), tuple(groups))


def _fallback_layout(
    lexicon: Lexicon, dataset: Dataset, relation_layout: RelationLayout | None
) -> RelationLayout | None:
    """The 2D fallback groups of the relations whose 3D groups replaced 2D ones on ``dataset``
    (None if there is no such relation)."""
    if relation_layout is None:
        return None
    envs = list(dataset.environments.values())
    fallback = {r: fallback_groups(lexicon.relations[r], envs) for r in relation_layout.relations}
    names = tuple(r for r, g in fallback.items() if g)
    return RelationLayout(names, tuple(fallback[r] for r in names)) if names else None


def _relations_from_content(
    relations: Any, lexicon: Lexicon, layout: FeatureLayout
) -> tuple[FeatureLayout, np.ndarray]:
    """The relation layout and parameters stored in a model file (none for plain models)."""
    if not relations:
        return layout, np.zeros(0)
    _require(isinstance(relations, dict), "relations must be an object")
    names = tuple(relations)
    _require(all(r in lexicon.relations for r in names), "model relations are not in its lexicon")
    rl, gamma = _stored_relation_parameters(relations, "relations")
    return dataclasses.replace(layout, relation_layout=rl), gamma


def _fallback_from_content(
    fallback: Any, relation_layout: RelationLayout | None
) -> tuple[RelationLayout | None, np.ndarray | None]:
    """The 2D fallback stored in a model file (None for files without one)."""
    if not fallback:
        return None, None
    _require(isinstance(fallback, dict), "relation_fallback must be an object")
    trained = relation_layout.relations if relation_layout is not None else ()
    _require(
        all(r in trained for r in fallback),
        "relation_fallback names relations the model has no parameters for",
    )
    return _stored_relation_parameters(fallback, "relation_fallback")


def _stored_relation_parameters(
    relations: dict[str, Any], key: str
) -> tuple[RelationLayout, np.ndarray]:
    """The layout and gamma of a model file's ``key`` ({relation: groups, feature_maps, coef})."""
    names = tuple(relations)
    _require(
        all(isinstance(relations[r], dict) for r in names),
        f"{key}: each relation must map to an object with groups, feature_maps and coef",
    )
    groups = tuple(tuple(relations[r]["groups"]) for r in names)
    _require(
        all(g in PAIR_GROUPS for gs in groups for g in gs),
        f"{key}: model uses pairwise feature groups unknown to this version",
    )
    rl = RelationLayout(names, groups)
    maps = rl.feature_maps()
    _require(
        all(maps[r] == relations[r]["feature_maps"] for r in names),
        f"{key}: model's relation feature maps differ from this version's; retrain the model",
    )
    gamma = np.concatenate(
        [np.asarray(relations[r]["coef"], dtype=np.float64).ravel() for r in names]
    )
    _require(
        gamma.size == rl.n_params and bool(np.all(np.isfinite(gamma))),
        f"{key}: relation coef has the wrong size or non-finite values",
    )
    return rl, gamma


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ModelFileError(message)


def _content_hash(content: dict[str, Any]) -> str:
    canonical = json.dumps(content, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()
