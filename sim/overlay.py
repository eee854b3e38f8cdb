"""Draw an identification distribution on the camera image: coloured outlines and labels."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

#: Colour scale from improbable to probable (RGB): dark blue, teal, yellow, red.
SCALE_ANCHORS = np.array([[40, 60, 160], [30, 160, 170], [250, 210, 40], [230, 40, 30]], float)
FONT = cv2.FONT_HERSHEY_SIMPLEX


class OverlayError(ValueError):
    """The inputs to :func:`draw_probabilities` do not fit together."""


def probability_color(probability: float) -> tuple[int, int, int]:
    """The scale's RGB colour for a probability in [0, 1] (values outside are clipped)."""
    position = float(np.clip(probability, 0.0, 1.0)) * (len(SCALE_ANCHORS) - 1)
    low = min(int(position), len(SCALE_ANCHORS) - 2)
    t = position - low
    rgb = (1 - t) * SCALE_ANCHORS[low] + t * SCALE_ANCHORS[low + 1]
    red, green, blue = (int(v) for v in np.round(rgb))
    return (red, green, blue)


def _as_mask(item: Any, shape: tuple[int, int], index: int) -> np.ndarray:
    mask = np.asarray(getattr(item, "mask", item))
    if mask.shape != shape:
        raise OverlayError(f"mask {index} has shape {mask.shape}, the image is {shape}")
    return mask.astype(np.uint8)


def _draw_label(
    image: np.ndarray, text: str, mask: np.ndarray, color: tuple[int, int, int]
) -> None:
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return
    scale, thickness = 0.42, 1
    (w, h), baseline = cv2.getTextSize(text, FONT, scale, thickness)
    x = int(np.clip(xs.mean() - w / 2, 1, image.shape[1] - w - 2))
    y = int(np.clip(ys.min() - 6, h + 2, image.shape[0] - baseline - 2))
    cv2.rectangle(image, (x - 2, y - h - 2), (x + w + 2, y + baseline), (20, 20, 20), -1)
    cv2.rectangle(image, (x - 2, y - h - 2), (x + w + 2, y + baseline), color, 1)
    cv2.putText(image, text, (x, y), FONT, scale, (255, 255, 255), thickness, cv2.LINE_AA)


def draw_probabilities(
    rgb: np.ndarray,
    objects_or_masks: Sequence[Any],
    probabilities: Sequence[float] | np.ndarray,
    labels: Sequence[str],
) -> np.ndarray:
    """A copy of ``rgb`` with each object's outline coloured by its probability and "id 0.91".

    ``objects_or_masks`` holds (H, W) boolean masks or objects with a ``mask`` attribute (such as
    :class:`sim.perception.ExtractedObject`); ``probabilities`` and ``labels`` follow its order.
    """
    image = np.asarray(rgb)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise OverlayError(f"rgb must be an (H, W, 3) uint8 image, got {image.shape} {image.dtype}")
    probs = np.asarray(probabilities, dtype=np.float64)
    if not len(objects_or_masks) == probs.size == len(labels):
        raise OverlayError(
            f"got {len(objects_or_masks)} objects, {probs.size} probabilities and "
            f"{len(labels)} labels; give one of each per object"
        )
    out = np.ascontiguousarray(image.copy())
    masks = [_as_mask(m, image.shape[:2], i) for i, m in enumerate(objects_or_masks)]
    order = np.argsort(probs, kind="stable")  # the most probable outline is drawn last, on top
    for i in order:
        contours, _ = cv2.findContours(masks[i], cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, contours, -1, probability_color(probs[i]), 2, cv2.LINE_AA)
    for i in order:
        _draw_label(out, f"{labels[i]} {probs[i]:.2f}", masks[i], probability_color(probs[i]))
    return out


def save_png(path: str, rgb: np.ndarray) -> None:
    """Write an RGB uint8 image as PNG; raises OSError naming the path if it cannot be written."""
    ok, encoded = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"could not encode the image for {path}")
    with open(path, "wb") as f:
        f.write(encoded.tobytes())
