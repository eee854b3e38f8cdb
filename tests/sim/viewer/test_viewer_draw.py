"""The live view's pure helpers: quaternions, probability colours, labels, grasp arrows."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest
import viser.transforms as vtf

from sim.viewer_draw import (
    PROBABILITY_ANCHORS,
    grasp_arrows,
    probability_colors,
    probability_label,
    xyzw_to_wxyz,
)


def test_xyzw_to_wxyz_gives_the_same_rotation_in_viser() -> None:
    rng = np.random.default_rng(3)
    for euler in rng.uniform(-np.pi, np.pi, size=(20, 3)):
        xyzw = p.getQuaternionFromEuler(euler.tolist())
        pybullet_matrix = np.array(p.getMatrixFromQuaternion(xyzw)).reshape(3, 3)
        viser_matrix = vtf.SO3(xyzw_to_wxyz(xyzw)).as_matrix()
        np.testing.assert_allclose(viser_matrix, pybullet_matrix, atol=1e-9)


def test_xyzw_to_wxyz_works_on_batches_and_refuses_wrong_shapes() -> None:
    batch = np.array([[0.1, 0.2, 0.3, 0.9], [0.0, 0.0, 1.0, 0.0]])
    np.testing.assert_array_equal(xyzw_to_wxyz(batch), [[0.9, 0.1, 0.2, 0.3], [0.0, 0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match="4 components"):
        xyzw_to_wxyz([1.0, 0.0, 0.0])


def _luminance(rgb: np.ndarray) -> np.ndarray:
    return rgb.astype(float) @ np.array([0.2126, 0.7152, 0.0722])


def test_probability_colors_span_the_scale_relative_to_the_most_likely() -> None:
    colors = probability_colors([0.0, 0.1, 0.2, 0.6, 0.1])
    assert colors.shape == (5, 3) and colors.dtype == np.uint8
    np.testing.assert_array_equal(colors[3], PROBABILITY_ANCHORS[-1])
    np.testing.assert_array_equal(colors[0], PROBABILITY_ANCHORS[0])
    np.testing.assert_array_equal(colors[1], colors[4])
    brightness = _luminance(colors[[0, 1, 2, 3]])
    assert np.all(np.diff(brightness) > 0)


def test_probability_colors_brighten_monotonically() -> None:
    colors = probability_colors(np.linspace(0.0, 1.0, 101))
    assert np.all(np.diff(_luminance(colors)) >= -1.0)  # rounding to uint8 may jitter by < 1


@pytest.mark.parametrize("bad", [[], [0.0, 0.0], [0.5, -0.1], [np.nan, 1.0], [[0.5, 0.5]]])
def test_probability_colors_refuse_invalid_distributions(bad: list) -> None:
    with pytest.raises(ValueError):
        probability_colors(bad)


def test_probability_label_shows_percent() -> None:
    assert probability_label("a", 0.625) == "a 62%"
    assert probability_label("x1", 0.004) == "x1 <1%"
    assert probability_label("b", 0.0) == "b 0%"


def test_grasp_arrows_close_on_the_grasp_point_along_the_direction() -> None:
    centre = np.array([0.1, 0.0, 0.03])
    arrows = grasp_arrows(centre, np.array([0.0, 2.0, 0.0]))
    assert arrows.shape == (2, 2, 3)
    for start, end in arrows:
        assert np.linalg.norm(end - centre) < np.linalg.norm(start - centre)
        direction = (end - start) / np.linalg.norm(end - start)
        assert abs(abs(direction[1]) - 1.0) < 1e-12
    with pytest.raises(ValueError, match="non-zero"):
        grasp_arrows(centre, np.zeros(3))
