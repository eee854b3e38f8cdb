"""Inter-annotator agreement over selected sets: mean pairwise Jaccard and Krippendorff's alpha
with the MASI distance (Passonneau 2006).

Alpha = 1 - D_o / D_e, with D_o the disagreement within units (tasks) and D_e the disagreement
between all pairable values pooled over units. Per task, alpha uses that task's D_o against the
pooled D_e (a unit alone has no expected disagreement of its own).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from itertools import combinations
from typing import Any

import numpy as np

Answer = frozenset[str]


def jaccard(a: Answer, b: Answer) -> float:
    """|a ∩ b| / |a ∪ b| (1 for two empty sets)."""
    union = len(a | b)
    return 1.0 if union == 0 else len(a & b) / union


def masi_distance(a: Answer, b: Answer) -> float:
    """MASI distance 1 - J * M, M = 1 equal, 2/3 subset, 1/3 overlapping, 0 disjoint."""
    if a == b:
        return 0.0
    common = a & b
    if not common:
        return 1.0
    monotonicity = 2 / 3 if common in (a, b) else 1 / 3
    return 1.0 - jaccard(a, b) * monotonicity


def mean_pairwise_jaccard(answers: Sequence[Answer]) -> float | None:
    """Mean Jaccard over every pair of answers to one task (None with fewer than two)."""
    pairs = list(combinations(answers, 2))
    if not pairs:
        return None
    return float(np.mean([jaccard(a, b) for a, b in pairs]))


def _distance_matrix(values: Sequence[Answer]) -> np.ndarray:
    n = len(values)
    matrix = np.zeros((n, n))
    for i, j in combinations(range(n), 2):
        matrix[i, j] = matrix[j, i] = masi_distance(values[i], values[j])
    return matrix


def _unit_disagreement(counts: np.ndarray, distances: np.ndarray) -> float:
    """Sum over ordered pairs of values in one unit of delta, divided by (m_u - 1)."""
    m = counts.sum()
    return float(counts @ distances @ counts) / (m - 1)


def krippendorff_alpha(units: Mapping[Any, Sequence[Answer]]) -> dict[str, object]:
    """Krippendorff's alpha (MASI) overall and per unit; units with < 2 answers are not pairable.

    Returns ``{"overall": float | None, "per_unit": {unit: float | None}}``.
    """
    pairable = {u: list(a) for u, a in units.items() if len(a) >= 2}
    values = sorted({v for answers in pairable.values() for v in answers}, key=sorted)
    per_unit: dict[Any, float | None] = {u: None for u in units}
    if not values:
        return {"overall": None, "per_unit": per_unit}
    index = {v: i for i, v in enumerate(values)}
    distances = _distance_matrix(values)
    unit_counts = {}
    for unit, answers in pairable.items():
        counts = np.zeros(len(values))
        for value, c in Counter(answers).items():
            counts[index[value]] = c
        unit_counts[unit] = counts
    totals = np.sum(list(unit_counts.values()), axis=0)
    n = totals.sum()
    expected = float(totals @ distances @ totals) / (n * (n - 1))
    observed_sum = {u: _unit_disagreement(c, distances) for u, c in unit_counts.items()}
    observed = sum(observed_sum.values()) / n
    if expected == 0:
        return {"overall": 1.0, "per_unit": {u: (1.0 if u in pairable else None) for u in units}}
    for unit, counts in unit_counts.items():
        per_unit[unit] = 1.0 - (observed_sum[unit] / counts.sum()) / expected
    return {"overall": 1.0 - observed / expected, "per_unit": per_unit}
