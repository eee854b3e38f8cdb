"""Agreement: Jaccard, MASI distance, Krippendorff's alpha (hand-computed cases)."""

from __future__ import annotations

import pytest

from backend.services.agreement import (
    jaccard,
    krippendorff_alpha,
    masi_distance,
    mean_pairwise_jaccard,
)

A, B, AB, BC = frozenset("a"), frozenset("b"), frozenset("ab"), frozenset("bc")


def test_masi_distance() -> None:
    assert masi_distance(A, A) == 0
    assert masi_distance(A, B) == 1
    assert masi_distance(AB, A) == pytest.approx(1 - 0.5 * 2 / 3)  # subset
    assert masi_distance(AB, BC) == pytest.approx(1 - (1 / 3) * (1 / 3))  # overlap


def test_mean_pairwise_jaccard() -> None:
    assert mean_pairwise_jaccard([A]) is None
    assert mean_pairwise_jaccard([A, A, AB]) == pytest.approx((1 + 0.5 + 0.5) / 3)
    assert jaccard(AB, BC) == pytest.approx(1 / 3)


def test_alpha_perfect_agreement_is_one() -> None:
    result = krippendorff_alpha({1: [A, A], 2: [B, B, B]})
    assert result["overall"] == pytest.approx(1.0)
    assert result["per_unit"] == {1: pytest.approx(1.0), 2: pytest.approx(1.0)}


def test_alpha_hand_computed() -> None:
    # values {a} x3, {b} x1: D_e = (3*1 + 1*3) / (4*3) = 0.5; D_o = (0 + 2/1) / 4 = 0.5
    result = krippendorff_alpha({1: [A, A], 2: [A, B]})
    assert result["overall"] == pytest.approx(0.0)
    per_unit = result["per_unit"]
    assert per_unit[1] == pytest.approx(1.0)
    assert per_unit[2] == pytest.approx(1 - (2 / 2) / 0.5)


def test_alpha_with_partial_overlap_lies_between() -> None:
    value = krippendorff_alpha({1: [AB, A, A], 2: [B, B, BC]})["overall"]
    assert 0.0 < value < 1.0


def test_units_with_one_answer_are_not_pairable() -> None:
    result = krippendorff_alpha({1: [A], 2: [A, B]})
    assert result["per_unit"][1] is None
    assert krippendorff_alpha({1: [A]})["overall"] is None
