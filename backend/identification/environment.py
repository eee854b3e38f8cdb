"""Environment: the objects perceived in one scene, each with its raw (non-contextual) features."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Raw 2D features computed from the RGB image and one mask per object (paper section IV-A).
#: x, y: mean pixel position / image width, height (x grows to the right, y grows downwards,
#: so small y is the image top). width, height: mask bounding-box extent / image width, height.
#: area: mask pixel count / image area. hue: circular mean hue in radians [0, 2pi), weighted
#: by saturation. hue_strength: length of that weighted mean resultant in [0, 1] (0 for grey or
#: white objects, whose hue is meaningless). lightness: mode of the HLS lightness in [0, 1].
RAW_2D_FEATURES: tuple[str, ...] = (
    "x",
    "y",
    "width",
    "height",
    "area",
    "hue",
    "hue_strength",
    "lightness",
)

#: Optional 3D features from an object's point cloud (metres, table frame): height above the
#: table, footprint extents (long and short side of the minimum-area rectangle), volume of the
#: footprint prism, and the centroid.
RAW_3D_FEATURES: tuple[str, ...] = (
    "height_3d",
    "extent_long",
    "extent_short",
    "volume",
    "centroid_x",
    "centroid_y",
    "centroid_z",
)


class InvalidEnvironmentError(ValueError):
    """An environment is malformed (empty, wrong shape, non-finite features)."""


EMPTY_ENVIRONMENT = "the environment has no objects; identification needs at least one object"


@dataclass(frozen=True, eq=False)
class Environment:
    """The objects of one scene.

    Parameters
    ----------
    name : str
        Unique name, e.g. ``"e1_1"``.
    object_ids : tuple of str, length n_objects
        The objects' ids in a fixed order; every probability vector follows this order.
    features : ndarray of shape (n_objects, n_raw_features)
        Raw features, one column per entry of ``feature_names``.
    feature_names : tuple of str
        Column names; defaults to :data:`RAW_2D_FEATURES`.
    category : int or None
        The environment's category (paper section IV-B), used by leave-one-category-out.
    """

    name: str
    object_ids: tuple[str, ...]
    features: np.ndarray
    feature_names: tuple[str, ...] = RAW_2D_FEATURES
    category: int | None = None
    _column: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        features = np.asarray(self.features, dtype=np.float64)
        if len(self.object_ids) == 0:
            raise InvalidEnvironmentError(f"{self.name}: {EMPTY_ENVIRONMENT}")
        if len(set(self.object_ids)) != len(self.object_ids):
            raise InvalidEnvironmentError(
                f"{self.name}: object ids must be unique, got {self.object_ids}"
            )
        expected = (len(self.object_ids), len(self.feature_names))
        if features.shape != expected:
            raise InvalidEnvironmentError(
                f"{self.name}: features must have shape {expected} (objects x feature names), "
                f"got {features.shape}"
            )
        if not np.all(np.isfinite(features)):
            raise InvalidEnvironmentError(f"{self.name}: features contain NaN or infinite values")
        features.setflags(write=False)
        object.__setattr__(self, "features", features)
        object.__setattr__(self, "object_ids", tuple(self.object_ids))
        object.__setattr__(self, "feature_names", tuple(self.feature_names))
        object.__setattr__(self, "_column", {n: i for i, n in enumerate(self.feature_names)})

    @property
    def n_objects(self) -> int:
        """Number of objects."""
        return len(self.object_ids)

    def has(self, name: str) -> bool:
        """Whether the raw feature ``name`` is present."""
        return name in self._column

    def column(self, name: str) -> np.ndarray:
        """The raw feature ``name`` of every object, shape (n_objects,)."""
        try:
            return self.features[:, self._column[name]]
        except KeyError:
            raise InvalidEnvironmentError(
                f"{self.name}: raw feature {name!r} is missing; "
                f"present: {', '.join(self.feature_names)}"
            ) from None

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready representation."""
        return {
            "name": self.name,
            "category": self.category,
            "object_ids": list(self.object_ids),
            "feature_names": list(self.feature_names),
            "features": self.features.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> Environment:
        """Inverse of :meth:`to_dict`."""
        return cls(
            name=str(data["name"]),
            object_ids=tuple(str(o) for o in data["object_ids"]),  # type: ignore[attr-defined]
            features=np.asarray(data["features"], dtype=np.float64),
            feature_names=tuple(str(n) for n in data["feature_names"]),  # type: ignore[attr-defined]
            category=None if data.get("category") is None else int(data["category"]),  # type: ignore[call-overload]
        )
