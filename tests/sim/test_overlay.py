"""Probability overlay: outlines coloured by probability, labels drawn, inputs checked."""

from __future__ import annotations

import numpy as np
import pytest

from sim.overlay import OverlayError, draw_probabilities, probability_color


def _scene() -> tuple[np.ndarray, list[np.ndarray]]:
    image = np.full((120, 160, 3), 128, dtype=np.uint8)
    left = np.zeros((120, 160), dtype=bool)
    left[60:90, 20:50] = True
    right = np.zeros((120, 160), dtype=bool)
    right[60:90, 100:130] = True
    return image, [left, right]


def test_scale_runs_from_cool_to_warm() -> None:
    low, high = probability_color(0.0), probability_color(1.0)
    assert low[2] > low[0] and high[0] > high[2]
    assert probability_color(-1.0) == low and probability_color(2.0) == high
    assert probability_color(0.5) not in (low, high)


def test_outlines_take_their_probability_colour() -> None:
    image, masks = _scene()
    out = draw_probabilities(image, masks, [0.9, 0.1], ["a", "b"])
    assert out.shape == image.shape and out.dtype == np.uint8
    assert np.array_equal(image, np.full_like(image, 128))  # the input is not modified
    for mask, p in zip(masks, (0.9, 0.1), strict=True):
        edge = mask & ~np.roll(mask, 1, axis=0)  # the top edge of the square
        colour = out[edge].astype(int).mean(axis=0)
        assert np.abs(colour - probability_color(p)).max() < 40
    # Labels are drawn above each object, with white text.
    above_left = out[40:60, 10:60]
    assert (above_left == 255).all(axis=2).any()


def test_objects_with_a_mask_attribute_are_accepted() -> None:
    image, masks = _scene()

    class Obj:
        def __init__(self, mask: np.ndarray) -> None:
            self.mask = mask

    a = draw_probabilities(image, [Obj(m) for m in masks], [0.5, 0.5], ["a", "b"])
    b = draw_probabilities(image, masks, np.array([0.5, 0.5]), ["a", "b"])
    assert np.array_equal(a, b)


def test_mismatched_inputs_are_rejected() -> None:
    image, masks = _scene()
    with pytest.raises(OverlayError, match="one of each per object"):
        draw_probabilities(image, masks, [1.0], ["a", "b"])
    with pytest.raises(OverlayError, match="the image is"):
        draw_probabilities(image, [np.zeros((10, 10), bool)], [1.0], ["a"])
    with pytest.raises(OverlayError, match="uint8 image"):
        draw_probabilities(image.astype(float), masks, [0.5, 0.5], ["a", "b"])
