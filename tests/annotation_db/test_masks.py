"""Mask run-length encoding and outlines."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from annotation_db.masks import MaskFormatError, decode_mask, encode_mask, mask_outline


@settings(max_examples=60, deadline=None)
@given(arrays(bool, st.tuples(st.integers(1, 12), st.integers(1, 12))))
def test_rle_round_trips(mask: np.ndarray) -> None:
    encoded = encode_mask(mask)
    assert sum(encoded["runs"]) == mask.size
    np.testing.assert_array_equal(decode_mask(encoded), mask)


def test_malformed_encodings_are_refused() -> None:
    with pytest.raises(MaskFormatError):
        decode_mask({"shape": [2, 2], "runs": [1, 1]})
    with pytest.raises(MaskFormatError):
        decode_mask({"runs": [4]})


def test_outline_follows_the_mask_boundary() -> None:
    mask = np.zeros((60, 80), np.uint8)
    cv2.circle(mask, (40, 30), 20, 1, thickness=-1)
    polygon = np.asarray(mask_outline(mask.astype(bool)), dtype=np.int32)
    redrawn = np.zeros_like(mask)
    cv2.fillPoly(redrawn, [polygon], 1)
    iou = np.logical_and(redrawn, mask).sum() / np.logical_or(redrawn, mask).sum()
    assert iou > 0.95
    assert mask_outline(np.zeros((5, 5), bool)) == []
