"""Object masks as JSON: row-major run-length encoding, and outline polygons from contours."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np


class MaskFormatError(ValueError):
    """A stored mask encoding is malformed."""


def encode_mask(mask: np.ndarray) -> dict[str, Any]:
    """Run-length encode a binary (H, W) mask: alternating run lengths, starting with zeros."""
    flat = np.asarray(mask, dtype=bool).ravel()
    changes = np.flatnonzero(np.diff(flat.astype(np.int8))) + 1
    bounds = np.concatenate([[0], changes, [flat.size]])
    runs = np.diff(bounds).tolist()
    if flat.size and flat[0]:
        runs = [0, *runs]
    return {"shape": list(mask.shape), "runs": runs}


def decode_mask(encoded: dict[str, Any]) -> np.ndarray:
    """Inverse of :func:`encode_mask`: a boolean (H, W) array."""
    try:
        height, width = (int(v) for v in encoded["shape"])
        runs = np.asarray(encoded["runs"], dtype=np.int64)
    except (KeyError, TypeError, ValueError) as exc:
        raise MaskFormatError(f"mask encoding needs 'shape' [h, w] and 'runs': {exc}") from None
    if runs.sum() != height * width or np.any(runs < 0):
        raise MaskFormatError(f"mask runs sum to {runs.sum()}, expected {height * width}")
    values = (np.arange(runs.size) % 2).astype(bool)
    return np.repeat(values, runs).reshape(height, width)


def mask_outline(mask: np.ndarray, tolerance_px: float = 1.0) -> list[list[int]]:
    """The outer contour of the mask's largest region as an image-pixel polygon [[x, y], ...]."""
    binary = np.asarray(mask, dtype=np.uint8)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return []
    largest = max(contours, key=cv2.contourArea)
    polygon = cv2.approxPolyDP(largest, tolerance_px, closed=True)
    if len(polygon) < 3:  # tiny masks: keep the exact contour
        polygon = largest
    return [[int(x), int(y)] for x, y in polygon.reshape(-1, 2)]
