"""Object features: raw features from an image and masks, and the contextual maps phi_s(o; E).

Raw features (paper section IV-A) are computed per object from the RGB image and its binary mask
by :func:`raw_features_2d`; see :data:`backend.identification.environment.RAW_2D_FEATURES`.

The model never sees raw features directly. Each lexicon symbol s is grounded in one *feature
group* g(s), and phi_s(o; E) = group_g(o; E) is that group's feature vector for object o in
environment E. The groups, exactly (z_E(v) is v standardised within the environment:
(v - mean_E v) / max(std_E v, floor), 0 for a one-object environment):

====================  ============================================================================
group                 phi(o; E)
====================  ============================================================================
horizontal            [z_E(x), x - 1/2]                          (floor 0.02)
vertical              [z_E(y), y - 1/2]                          (floor 0.02)
shape                 [z_E(width), z_E(height), log(width / height)]   (floor 0.005)
size                  [z_E(log area)]                            (floor 0.05)
hue                   [s cos h, s sin h, s cos 2h, s sin 2h], s = hue_strength, h = hue
lightness             [lightness, z_E(lightness)]                (floor 0.02)
height_3d             [z_E(height_3d)]                           (floor 0.005 m)   optional, 3D
footprint_3d          [z_E(extent_long), z_E(extent_short)]      (floor 0.005 m)   optional, 3D
volume_3d             [z_E(log volume)]                          (floor 0.05)      optional, 3D
====================  ============================================================================

Why: contextual z-scores make ``left`` mean "the leftmost here" whatever the spread of the
scene, and the absolute offsets keep a weak prior where a scene is symmetric. Hue enters as
saturation-weighted first and second circular harmonics, so a symbol's score
beta1 s cos h + beta2 s sin h + ... can peak anywhere on the hue circle (``green`` in the middle)
and grey or white objects (s ~ 0) get no colour evidence. A constant feature would cancel in the
softmax over objects, so no group has one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from backend.identification.environment import RAW_2D_FEATURES, Environment


def _zscore(values: np.ndarray, floor: float) -> np.ndarray:
    if values.shape[0] < 2:
        return np.zeros_like(values)
    return (values - values.mean()) / max(float(values.std()), floor)


class _OneEnvironment:
    """The objects of one environment, as the feature maps see them."""

    __slots__ = ("env",)

    def __init__(self, env: Environment) -> None:
        self.env = env

    def column(self, name: str) -> np.ndarray:
        """Raw feature ``name`` of every object."""
        return self.env.column(name)

    def z(self, values: np.ndarray, floor: float) -> np.ndarray:
        """``values`` standardised within the environment."""
        return _zscore(values, floor)


class _ManyEnvironments:
    """The objects of several environments stacked in order; z-scores stay per environment."""

    def __init__(self, envs: Sequence[Environment]) -> None:
        self.envs = envs
        sizes = np.array([e.n_objects for e in envs], dtype=np.int64)
        self._starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        self._segment = np.repeat(np.arange(sizes.size), sizes)
        self._n = sizes.astype(np.float64)
        self._single = (sizes < 2)[self._segment]

    def column(self, name: str) -> np.ndarray:
        """Raw feature ``name`` of every object of every environment."""
        return np.concatenate([e.column(name) for e in self.envs])

    def z(self, values: np.ndarray, floor: float) -> np.ndarray:
        """``values`` standardised within each environment (two-pass, like ``np.std``)."""
        mean = np.add.reduceat(values, self._starts) / self._n
        deviation = values - mean[self._segment]
        std = np.sqrt(np.add.reduceat(deviation * deviation, self._starts) / self._n)
        out = deviation / np.maximum(std, floor)[self._segment]
        out[self._single] = 0.0
        return out


Objects = _OneEnvironment | _ManyEnvironments


def _horizontal(v: Objects) -> np.ndarray:
    x = v.column("x")
    return np.column_stack([v.z(x, 0.02), x - 0.5])


def _vertical(v: Objects) -> np.ndarray:
    y = v.column("y")
    return np.column_stack([v.z(y, 0.02), y - 0.5])


def _shape(v: Objects) -> np.ndarray:
    w, h = v.column("width"), v.column("height")
    aspect = np.log(np.maximum(w, 1e-6) / np.maximum(h, 1e-6))
    return np.column_stack([v.z(w, 0.005), v.z(h, 0.005), aspect])


def _size(v: Objects) -> np.ndarray:
    return v.z(np.log(np.maximum(v.column("area"), 1e-9)), 0.05)[:, None]


def _hue(v: Objects) -> np.ndarray:
    h, s = v.column("hue"), v.column("hue_strength")
    return np.column_stack([s * np.cos(h), s * np.sin(h), s * np.cos(2 * h), s * np.sin(2 * h)])


def _lightness(v: Objects) -> np.ndarray:
    light = v.column("lightness")
    return np.column_stack([light, v.z(light, 0.02)])


def _height_3d(v: Objects) -> np.ndarray:
    return v.z(v.column("height_3d"), 0.005)[:, None]


def _footprint_3d(v: Objects) -> np.ndarray:
    return np.column_stack(
        [v.z(v.column("extent_long"), 0.005), v.z(v.column("extent_short"), 0.005)]
    )


def _volume_3d(v: Objects) -> np.ndarray:
    return v.z(np.log(np.maximum(v.column("volume"), 1e-12)), 0.05)[:, None]


@dataclass(frozen=True)
class FeatureGroup:
    """A named feature map: raw columns it needs, its output names, and the function."""

    name: str
    requires: tuple[str, ...]
    outputs: tuple[str, ...]
    function: Callable[[Objects], np.ndarray]

    @property
    def size(self) -> int:
        """Number of features the group produces."""
        return len(self.outputs)

    def compute(self, env: Environment) -> np.ndarray:
        """The group's features of every object of ``env``, shape (n_objects, size)."""
        return self.function(_OneEnvironment(env))

    def compute_many(self, envs: Sequence[Environment]) -> np.ndarray:
        """The same for several environments at once, rows stacked in order."""
        return self.function(_ManyEnvironments(envs))


FEATURE_GROUPS: dict[str, FeatureGroup] = {
    g.name: g
    for g in (
        FeatureGroup("horizontal", ("x",), ("z_x", "x_centred"), _horizontal),
        FeatureGroup("vertical", ("y",), ("z_y", "y_centred"), _vertical),
        FeatureGroup("shape", ("width", "height"), ("z_width", "z_height", "log_aspect"), _shape),
        FeatureGroup("size", ("area",), ("z_log_area",), _size),
        FeatureGroup(
            "hue", ("hue", "hue_strength"), ("s_cos_h", "s_sin_h", "s_cos_2h", "s_sin_2h"), _hue
        ),
        FeatureGroup("lightness", ("lightness",), ("lightness", "z_lightness"), _lightness),
        FeatureGroup("height_3d", ("height_3d",), ("z_height_3d",), _height_3d),
        FeatureGroup(
            "footprint_3d",
            ("extent_long", "extent_short"),
            ("z_extent_long", "z_extent_short"),
            _footprint_3d,
        ),
        FeatureGroup("volume_3d", ("volume",), ("z_log_volume",), _volume_3d),
    )
}


def group_features(env: Environment, groups: Sequence[str]) -> np.ndarray:
    """Concatenated features of ``groups`` for every object, shape (n_objects, sum of sizes)."""
    return np.column_stack([FEATURE_GROUPS[g].compute(env) for g in groups])


def group_features_many(envs: Sequence[Environment], groups: Sequence[str]) -> np.ndarray:
    """:func:`group_features` of several environments, rows stacked in order (vectorised)."""
    objects = _ManyEnvironments(envs)
    return np.column_stack([FEATURE_GROUPS[g].function(objects) for g in groups])


# ----------------------------------------------------------------------------- raw features


class MaskError(ValueError):
    """An image or mask given to feature extraction is malformed."""


def raw_features_2d(image_rgb: np.ndarray, masks: Sequence[np.ndarray]) -> np.ndarray:
    """Raw 2D features of each masked object.

    Parameters
    ----------
    image_rgb : ndarray of shape (H, W, 3), uint8
        The camera image, RGB order.
    masks : sequence of n_objects ndarrays of shape (H, W), bool or uint8
        One binary mask per object; each must contain at least one pixel.

    Returns
    -------
    features : ndarray of shape (n_objects, len(RAW_2D_FEATURES))
        Columns in the order of :data:`RAW_2D_FEATURES`.
    """
    image = np.asarray(image_rgb)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise MaskError(
            f"image must be an (H, W, 3) uint8 RGB array, got {image.shape} {image.dtype}"
        )
    height, width = image.shape[:2]
    hls = cv2.cvtColor(image, cv2.COLOR_RGB2HLS)
    rows = []
    for index, mask in enumerate(masks):
        mask = np.asarray(mask).astype(bool, copy=False)
        if mask.shape != (height, width):
            raise MaskError(f"mask {index} has shape {mask.shape}, image is {(height, width)}")
        ys, xs = np.nonzero(mask)
        if xs.size == 0:
            raise MaskError(f"mask {index} is empty")
        rows.append(_object_row(hls[ys, xs], xs, ys, width, height))
    if not rows:
        return np.zeros((0, len(RAW_2D_FEATURES)))
    return np.asarray(rows, dtype=np.float64)


def _object_row(
    hls_pixels: np.ndarray, xs: np.ndarray, ys: np.ndarray, width: int, height: int
) -> list[float]:
    # OpenCV's 8-bit HLS: H in [0, 180) (degrees / 2), L and S in [0, 255].
    hue = hls_pixels[:, 0].astype(np.float64) * (np.pi / 90.0)
    light = hls_pixels[:, 1]
    saturation = hls_pixels[:, 2].astype(np.float64) / 255.0
    c = float(np.mean(saturation * np.cos(hue)))
    s = float(np.mean(saturation * np.sin(hue)))
    mean_hue = float(np.arctan2(s, c) % (2 * np.pi))
    strength = float(np.hypot(c, s))
    light_mode = float(np.argmax(np.bincount(light, minlength=256)) / 255.0)
    return [
        float(xs.mean() + 0.5) / width,
        float(ys.mean() + 0.5) / height,
        float(xs.max() - xs.min() + 1) / width,
        float(ys.max() - ys.min() + 1) / height,
        float(xs.size) / (width * height),
        mean_hue,
        strength,
        light_mode,
    ]
