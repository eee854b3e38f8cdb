"""Pure helpers of the live view: the quaternion convention, the probability colour scale, labels.

Nothing here talks to viser or pybullet, so these pieces are tested without a server or a browser.
"""

from __future__ import annotations

import numpy as np

#: Anchors of the probability colour scale (matplotlib's "plasma", RGB 0..255), low to high.
#: Plasma avoids the pure red, green, blue and yellow of the painted blocks at its low end and
#: stays readable for colour-blind viewers.
PROBABILITY_ANCHORS = np.array(
    [[13, 8, 135], [126, 3, 168], [204, 71, 120], [248, 149, 64], [240, 249, 33]], dtype=np.float64
)


def xyzw_to_wxyz(quaternion: np.ndarray | tuple[float, ...] | list[float]) -> np.ndarray:
    """A pybullet quaternion (x, y, z, w) as viser's (w, x, y, z); works on (..., 4) arrays."""
    q = np.asarray(quaternion, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise ValueError(f"a quaternion has 4 components, got shape {q.shape}")
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def check_probabilities(probabilities: np.ndarray | list[float]) -> np.ndarray:
    """The probabilities as a float array, after checking they are finite, >= 0 and not all zero."""
    p = np.asarray(probabilities, dtype=np.float64)
    if p.ndim != 1 or p.size == 0:
        raise ValueError(f"probabilities must be a non-empty 1-D array, got shape {p.shape}")
    if not np.all(np.isfinite(p)) or np.any(p < 0):
        raise ValueError(f"probabilities must be finite and >= 0, got {p.tolist()}")
    if p.max() <= 0:
        raise ValueError("probabilities are all zero; nothing to draw")
    return p


def probability_colors(probabilities: np.ndarray | list[float]) -> np.ndarray:
    """RGB colours (n, 3) uint8 on the plasma scale, relative to the most likely object.

    The most likely object gets the top of the scale and an object with probability 0 the bottom:
    the colours compare objects within one distribution, the labels carry the absolute values.
    """
    p = check_probabilities(probabilities)
    t = p / p.max()
    position = t * (len(PROBABILITY_ANCHORS) - 1)
    low = np.minimum(np.floor(position).astype(int), len(PROBABILITY_ANCHORS) - 2)
    frac = (position - low)[:, None]
    rgb = PROBABILITY_ANCHORS[low] * (1 - frac) + PROBABILITY_ANCHORS[low + 1] * frac
    return np.rint(rgb).astype(np.uint8)


def probability_label(block_id: str, probability: float) -> str:
    """The text drawn above a block, e.g. ``a 62%`` (``<1%`` for tiny values)."""
    percent = 100.0 * probability
    return f"{block_id} {'<1' if 0 < percent < 1 else f'{percent:.0f}'}%"


def grasp_arrows(position: np.ndarray, direction: np.ndarray, reach: float = 0.11) -> np.ndarray:
    """Two arrows (2, 2, 3) pointing at ``position`` from both sides along the closing direction."""
    d = np.asarray(direction, dtype=np.float64)
    norm = np.linalg.norm(d)
    if not np.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"the grasp direction must be a non-zero vector, got {d.tolist()}")
    d = d / norm
    c = np.asarray(position, dtype=np.float64)
    tip = 0.035
    return np.stack([[c - reach * d, c - tip * d], [c + reach * d, c + tip * d]])
