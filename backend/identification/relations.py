"""Relational symbols: pairwise feature groups psi_r(o, l; E) and the relational part of a fit.

A relational description ``red next_to blue`` has referent symbols (``red``), one relation
(``next_to``) and landmark symbols (``blue``). The model scores it log-linearly with the
*expected* relation features under the landmark distribution (see ``docs/relations.md``):

    score(o) = sum_{s in D_ref} phi_s(o)^T beta_s + psibar_r(o)^T gamma_r,
    psibar_r(o) = sum_{l != o} P(l | D_lm) psi_r(o, l) / sum_{l != o} P(l | D_lm)

where P(l | D_lm) is the same model's distribution for the landmark symbols alone.

Pairwise groups (contextual: every offset is divided by a spread of the environment, so
``left_of`` means "to the left, at the scale of this scene"):

==============  ===========================================================================
group           psi(o, l; E)
==============  ===========================================================================
offset_2d       [(x_o - x_l) / s_x, (y_o - y_l) / s_y]; s = max(std_E, 0.02)
distance_2d     [d_ol / mean_E d, (d_ol / mean_E d)^2]; d the image distance of the centres
stack_2d        [overlap_x(o, l), (y_o - y_l) / s_y, |gap_y(o, l)| / max(h_l, 0.005)]
stack_3d        [dz / 0.05 m, d_xy / 0.05 m, exp(-(d_xy / extent_short_l)^2)]      (3D only)
offset_3d       [tanh(dx / 0.05 m), tanh(dy / 0.05 m)] on the table plane          (3D only)
alignment_3d    [(|dx| - |dy|) / d_xy]: +1 side by side along x, -1 along y          (3D only)
distance_3d     [exp(-(d_xy / 0.2 m)^2), exp(-(d_xy / nearest_o - 1)^2 / 0.25)]        (3D only)
==============  ===========================================================================

overlap_x is the length of the overlap of the two image bounding boxes along x divided by the
referent's width; gap_y the image distance between the referent's bottom edge and the
landmark's centre (a block on another covers the upper part of its top face). dz is the centroid
height difference and d_xy the centroid distance in the table plane (metres).

The table-plane groups read the 3D centroids (metres, table frame: +x to the camera's right, +y
away from the camera, so ``behind`` is dy > 0). Their offsets saturate (a block 5 cm to the left
is as much "left of" as one 30 cm to the left); ``distance_3d`` says whether the landmark is
within reach (0.2 m) and whether it is about as near as the referent's nearest neighbour
(nearest_o, the distance to the closest other object, at least 1 cm). On data with 3D features
they replace ``offset_2d`` and ``distance_2d`` (:attr:`PairGroup.replaces`); on 2D-only data
they are dropped and the 2D groups are used. A model fitted on 3D data also keeps a fit of the
2D groups (:func:`fallback_groups`) for environments without the 3D columns.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from backend.identification.environment import RAW_3D_FEATURES, Environment

POSITION_FLOOR = 0.02
DISTANCE_FLOOR = 0.02
HEIGHT_FLOOR = 0.005
METRE_SCALE = 0.05
#: Table-plane offset at which a direction is clear (metres; tanh(1) = 0.76).
PLANE_OFFSET_SCALE = 0.05
#: Table-plane distance beyond which a landmark is out of reach (metres).
PLANE_RANGE = 0.2
#: Width of "about as near as the nearest neighbour", in squared distance ratio.
NEAREST_WIDTH = 0.25
NEAREST_FLOOR = 0.01


def _spread(values: np.ndarray, floor: float) -> float:
    return max(float(values.std()), floor) if values.size > 1 else 1.0


def _differences(values: np.ndarray) -> np.ndarray:
    """values[o] - values[l] for every (o, l)."""
    return values[:, None] - values[None, :]


def _offset_2d(env: Environment) -> np.ndarray:
    x, y = env.column("x"), env.column("y")
    dx = _differences(x) / _spread(x, POSITION_FLOOR)
    dy = _differences(y) / _spread(y, POSITION_FLOOR)
    return np.stack([dx, dy], axis=-1)


def _distance_2d(env: Environment) -> np.ndarray:
    x, y = env.column("x"), env.column("y")
    d = np.hypot(_differences(x), _differences(y))
    n = d.shape[0]
    mean = d.sum() / (n * (n - 1)) if n > 1 else 1.0
    scaled = d / max(float(mean), DISTANCE_FLOOR)
    return np.stack([scaled, scaled**2], axis=-1)


def _stack_2d(env: Environment) -> np.ndarray:
    x, y = env.column("x"), env.column("y")
    w, h = env.column("width"), env.column("height")
    left = np.maximum((x - w / 2)[:, None], (x - w / 2)[None, :])
    right = np.minimum((x + w / 2)[:, None], (x + w / 2)[None, :])
    overlap = np.clip(right - left, 0.0, None) / np.maximum(w, 1e-6)[:, None]
    dy = _differences(y) / _spread(y, POSITION_FLOOR)
    gap = np.abs((y + h / 2)[:, None] - y[None, :]) / np.maximum(h, HEIGHT_FLOOR)[None, :]
    return np.stack([overlap, dy, gap], axis=-1)


def _stack_3d(env: Environment) -> np.ndarray:
    cx, cy, cz = env.column("centroid_x"), env.column("centroid_y"), env.column("centroid_z")
    d_xy = np.hypot(_differences(cx), _differences(cy))
    short = np.maximum(env.column("extent_short"), HEIGHT_FLOOR)[None, :]
    return np.stack(
        [_differences(cz) / METRE_SCALE, d_xy / METRE_SCALE, np.exp(-((d_xy / short) ** 2))],
        axis=-1,
    )


def _plane_offsets(env: Environment) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """dx[o, l], dy[o, l] and the distance between the centroids on the table plane (metres)."""
    dx = _differences(env.column("centroid_x"))
    dy = _differences(env.column("centroid_y"))
    return dx, dy, np.hypot(dx, dy)


def _offset_3d(env: Environment) -> np.ndarray:
    dx, dy, _ = _plane_offsets(env)
    return np.stack([np.tanh(dx / PLANE_OFFSET_SCALE), np.tanh(dy / PLANE_OFFSET_SCALE)], axis=-1)


def _alignment_3d(env: Environment) -> np.ndarray:
    dx, dy, d = _plane_offsets(env)
    along = np.divide(np.abs(dx) - np.abs(dy), d, out=np.zeros_like(d), where=d > 0)
    return along[..., None]


def _nearest_distance(d: np.ndarray) -> np.ndarray:
    """Each object's distance to its closest other object (at least NEAREST_FLOOR)."""
    if d.shape[0] < 2:
        return np.ones(d.shape[0])
    off_diagonal = np.where(np.eye(d.shape[0], dtype=bool), np.inf, d)
    return np.maximum(off_diagonal.min(axis=1), NEAREST_FLOOR)


def _distance_3d(env: Environment) -> np.ndarray:
    _, _, d = _plane_offsets(env)
    ratio = d / _nearest_distance(d)[:, None]
    within = np.exp(-((d / PLANE_RANGE) ** 2))
    nearest_like = np.exp(-((ratio - 1.0) ** 2) / NEAREST_WIDTH)
    return np.stack([within, nearest_like], axis=-1)


@dataclass(frozen=True)
class PairGroup:
    """A named pairwise feature map: the raw columns it needs, its outputs and the function."""

    name: str
    requires: tuple[str, ...]
    outputs: tuple[str, ...]
    function: Callable[[Environment], np.ndarray]
    #: groups this one stands in for when both are usable (the 2D fallbacks of a 3D group)
    replaces: tuple[str, ...] = ()

    @property
    def size(self) -> int:
        """Number of features per (referent, landmark) pair."""
        return len(self.outputs)

    def compute(self, env: Environment) -> np.ndarray:
        """psi(o, l) for every ordered pair of objects, shape (n_objects, n_objects, size)."""
        return self.function(env)


_PLANE_COLUMNS = ("centroid_x", "centroid_y")

PAIR_GROUPS: dict[str, PairGroup] = {
    g.name: g
    for g in (
        PairGroup("offset_2d", ("x", "y"), ("dx_z", "dy_z"), _offset_2d),
        PairGroup("distance_2d", ("x", "y"), ("distance", "distance_squared"), _distance_2d),
        PairGroup(
            "stack_2d",
            ("x", "y", "width", "height"),
            ("overlap_x", "dy_z", "gap_y"),
            _stack_2d,
        ),
        PairGroup(
            "stack_3d",
            ("centroid_x", "centroid_y", "centroid_z", "extent_short"),
            ("dz", "distance_xy", "footprint_overlap"),
            _stack_3d,
        ),
        PairGroup(
            "offset_3d",
            _PLANE_COLUMNS,
            ("dx_plane", "dy_plane"),
            _offset_3d,
            replaces=("offset_2d",),
        ),
        PairGroup("alignment_3d", _PLANE_COLUMNS, ("along_x",), _alignment_3d),
        PairGroup(
            "distance_3d",
            _PLANE_COLUMNS,
            ("within_range", "nearest_like"),
            _distance_3d,
            replaces=("distance_2d",),
        ),
    )
}


def _with_columns(groups: Sequence[str], envs: Sequence[Environment]) -> list[str]:
    """The groups among ``groups`` whose raw columns every environment in ``envs`` has."""
    return [g for g in groups if all(all(e.has(r) for r in PAIR_GROUPS[g].requires) for e in envs)]


def usable_groups(groups: Sequence[str], envs: Sequence[Environment]) -> tuple[str, ...]:
    """The groups among ``groups`` whose raw columns every environment in ``envs`` has, less
    those that another usable group of ``groups`` replaces."""
    usable = _with_columns(groups, envs)
    replaced = {r for g in usable for r in PAIR_GROUPS[g].replaces}
    return tuple(g for g in usable if g not in replaced)


def fallback_groups(groups: Sequence[str], envs: Sequence[Environment]) -> tuple[str, ...]:
    """The groups a relation listing ``groups`` falls back to on an environment without 3D
    features (an image sent without depth): its usable groups on ``envs`` that read no 3D
    column, e.g. the 2D groups of ``left_of`` or ``stack_2d`` of ``on``; () when its groups on
    ``envs`` read no 3D column, or no 2D group is left."""
    used = usable_groups(groups, envs)
    if not any(_reads_3d(g) for g in used):
        return ()
    return usable_groups([g for g in groups if not _reads_3d(g)], envs)


def _reads_3d(group: str) -> bool:
    return bool(set(PAIR_GROUPS[group].requires) & set(RAW_3D_FEATURES))


def missing_columns(env: Environment, groups: Sequence[str]) -> list[str]:
    """The raw columns that ``groups`` need and ``env`` lacks, sorted."""
    return sorted({r for g in groups for r in PAIR_GROUPS[g].requires if not env.has(r)})


def pair_features(env: Environment, groups: Sequence[str]) -> np.ndarray:
    """Concatenated pairwise features of ``groups``, shape (n_objects, n_objects, sum of sizes)."""
    return np.concatenate([PAIR_GROUPS[g].compute(env) for g in groups], axis=-1)


def landmark_weights(p_landmark: np.ndarray) -> np.ndarray:
    """W[o, l] = P(l) / sum_{l' != o} P(l') for l != o; 0 on the diagonal (all 0 if n = 1)."""
    n = p_landmark.size
    w = np.broadcast_to(p_landmark, (n, n)).copy()
    np.fill_diagonal(w, 0.0)
    total = w.sum(axis=1, keepdims=True)
    return np.divide(w, total, out=np.zeros_like(w), where=total > 0)


def expected_pair_features(psi: np.ndarray, p_landmark: np.ndarray) -> np.ndarray:
    """psibar(o) = sum_{l != o} W[o, l] psi(o, l), shape (n_objects, n_features)."""
    return np.einsum("ol,olk->ok", landmark_weights(p_landmark), psi)


# ----------------------------------------------------------------------------- fitting data


@dataclass(frozen=True)
class RelationLayout:
    """Relation parameters, appended after the unary ones: relation r owns columns
    ``offset[i]:offset[i + 1]`` of the relation block, multiplying its groups' features."""

    relations: tuple[str, ...]
    groups: tuple[tuple[str, ...], ...]

    @property
    def sizes(self) -> tuple[int, ...]:
        """Number of parameters of each relation."""
        return tuple(sum(PAIR_GROUPS[g].size for g in gs) for gs in self.groups)

    @property
    def offset(self) -> np.ndarray:
        """Start of each relation's parameters in the relation block (n_relations + 1,)."""
        return np.concatenate([[0], np.cumsum(self.sizes)]).astype(np.int64)

    @property
    def n_params(self) -> int:
        """Number of relation parameters."""
        return int(sum(self.sizes))

    def feature_maps(self) -> dict[str, list[dict[str, str]]]:
        """Each relation's parameters as (group, feature name), JSON-ready."""
        return {
            r: [{"group": g, "feature": out} for g in gs for out in PAIR_GROUPS[g].outputs]
            for r, gs in zip(self.relations, self.groups, strict=True)
        }


@dataclass
class RelationalPart:
    """The relational pairs of a design, keyed by design pair.

    ``lm_phi`` holds the unary features of each relational pair's landmark description (one row
    per object, contiguous per relational pair), so P(l | D_lm) = segment softmax of
    ``lm_phi @ beta``. Entries are the ordered pairs (o, l), o != l, of each relational pair's
    environment; ``psi`` holds psi_r(o, l) in the columns of the pair's relation.
    """

    rel_pair: np.ndarray  # (n_rel,) design pair of each relational pair, ascending
    rel_n: np.ndarray  # (n_rel,) objects in its environment
    lm_phi: Any  # scipy.sparse csr (sum rel_n, n_unary_params)
    entry_rel: np.ndarray  # (n_entries,) relational pair of each entry
    entry_o: np.ndarray  # (n_entries,) referent object index
    entry_l: np.ndarray  # (n_entries,) landmark object index
    psi: Any  # scipy.sparse csr (n_entries, n_relation_params)

    @property
    def lm_start(self) -> np.ndarray:
        """First landmark row of each relational pair (n_rel + 1,)."""
        return np.concatenate([[0], np.cumsum(self.rel_n)]).astype(np.int64)

    def landmark_proba(self, beta: np.ndarray) -> np.ndarray:
        """P(l | D_lm) for every landmark row under unary parameters ``beta``."""
        scores = self.lm_phi @ beta
        if scores.size == 0:
            return scores
        start = self.lm_start
        seg = np.repeat(np.arange(self.rel_n.size), self.rel_n)
        e = np.exp(scores - np.maximum.reduceat(scores, start[:-1])[seg])
        return e / np.bincount(seg, weights=e, minlength=self.rel_n.size)[seg]

    def block(self, beta: np.ndarray, pair_start: np.ndarray, n_rows: int) -> Any:
        """The relation columns of the design, psibar_r(o), under the landmark of ``beta``."""
        p = self.landmark_proba(beta)
        start = self.lm_start[self.entry_rel]
        p_l = p[start + self.entry_l]
        row = pair_start[self.rel_pair[self.entry_rel]] + self.entry_o
        total = np.bincount(row, weights=p_l, minlength=n_rows)[row]
        w = np.divide(p_l, total, out=np.zeros_like(p_l), where=total > 0)
        n_entries = w.size
        spread = sp.csr_matrix((w, (row, np.arange(n_entries))), shape=(n_rows, n_entries))
        out = (spread @ self.psi).tocsr()
        out.sort_indices()
        return out

    def subset(self, pair_mask: np.ndarray) -> RelationalPart | None:
        """The part restricted to the design pairs where ``pair_mask`` is true (None if none)."""
        keep = pair_mask[self.rel_pair]
        if not keep.any():
            return None
        new_pair = np.cumsum(pair_mask) - 1
        new_rel = np.cumsum(keep) - 1
        lm_keep = np.repeat(keep, self.rel_n)
        entry_keep = keep[self.entry_rel]
        return RelationalPart(
            rel_pair=new_pair[self.rel_pair[keep]],
            rel_n=self.rel_n[keep],
            lm_phi=self.lm_phi[np.flatnonzero(lm_keep)],
            entry_rel=new_rel[self.entry_rel[entry_keep]],
            entry_o=self.entry_o[entry_keep],
            entry_l=self.entry_l[entry_keep],
            psi=self.psi[np.flatnonzero(entry_keep)],
        )


def compile_relational(
    envs: Sequence[Environment],
    pair_environment: np.ndarray,
    pair_relation: Sequence[tuple[str, tuple[str, ...]] | None],
    relation_layout: RelationLayout,
    landmark_phi: Callable[[np.ndarray, list[tuple[str, ...]]], Any],
) -> RelationalPart | None:
    """Build the :class:`RelationalPart` of a design (None if no pair is relational).

    ``landmark_phi(pair_environment_subset, landmark_descriptions)`` gives the unary design rows
    of those (environment, landmark description) pairs, as the unary design builds them.
    """
    rel_pair = np.array([i for i, r in enumerate(pair_relation) if r is not None], dtype=np.int64)
    if rel_pair.size == 0:
        return None
    index = {r: i for i, r in enumerate(relation_layout.relations)}
    offset = relation_layout.offset
    rel_env = pair_environment[rel_pair]
    rel_n = np.array([envs[e].n_objects for e in rel_env], dtype=np.int64)
    psi_cache: dict[tuple[int, str], np.ndarray] = {}
    blocks, entry_rel, entry_o, entry_l = [], [], [], []
    for k, (pair, env_index) in enumerate(zip(rel_pair, rel_env, strict=True)):
        relation = pair_relation[pair][0]
        r = index[relation]
        key = (int(env_index), relation)
        psi = psi_cache.get(key)
        if psi is None:
            psi = pair_features(envs[env_index], relation_layout.groups[r])
            psi_cache[key] = psi
        n = psi.shape[0]
        o, lm = np.nonzero(~np.eye(n, dtype=bool))
        values = psi[o, lm]  # (n_entries, size_r)
        rows = np.repeat(np.arange(o.size), values.shape[1])
        cols = np.tile(np.arange(offset[r], offset[r + 1]), o.size)
        blocks.append((values.ravel(), rows, cols, o.size))
        entry_rel.append(np.full(o.size, k, dtype=np.int64))
        entry_o.append(o)
        entry_l.append(lm)
    starts = np.cumsum([0] + [b[3] for b in blocks])
    data = np.concatenate([b[0] for b in blocks])
    rows = np.concatenate([b[1] + s for b, s in zip(blocks, starts[:-1], strict=True)])
    cols = np.concatenate([b[2] for b in blocks])
    psi_matrix = sp.csr_matrix(
        (data, (rows, cols)), shape=(int(starts[-1]), relation_layout.n_params)
    )
    landmarks = [pair_relation[p][1] for p in rel_pair]
    return RelationalPart(
        rel_pair=rel_pair,
        rel_n=rel_n,
        lm_phi=landmark_phi(rel_env, landmarks),
        entry_rel=np.concatenate(entry_rel),
        entry_o=np.concatenate(entry_o).astype(np.int64),
        entry_l=np.concatenate(entry_l).astype(np.int64),
        psi=psi_matrix,
    )
