"""``/identify``: an environment (stored, from a scene, or from an image) -> ranked objects.

Stored environments come from the in-memory catalogue (the hot path: no database, no I/O).
Scenes are built and seen by the simulated head camera (``sim.observe``); images are segmented
by a label mask when given, by depth with the head camera's intrinsics when given, else by a
2D colour-difference segmentation of the table-top image.
"""

from __future__ import annotations

import base64
import binascii
import io
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from PIL import Image, UnidentifiedImageError

from backend.identification.environment import Environment, InvalidEnvironmentError
from backend.identification.features import raw_features_2d
from backend.identification.pragmatics import pragmatic_proba
from backend.services.registry import ServedModel

MAX_OBJECTS = 64
#: A 2D-segmented region must cover at least this share of the image to count as an object.
MIN_REGION_SHARE = 0.0003


class IdentifyError(ValueError):
    """The request cannot be answered; the message says what to fix (HTTP 422)."""


@dataclass(frozen=True)
class RankedObject:
    """One object's probability and each symbol's contribution to its score."""

    id: str
    probability: float
    contributions: dict[str, float]


@dataclass(frozen=True)
class Scores:
    """P(o | D; E) per object and each term's contribution to the object's score.

    ``terms`` are the description's words, each once (a relational description's relation word
    carries the relation's term; its landmark words that are not also referent words carry 0).
    Plain lists: an environment has a handful of objects, for which Python's floats are
    quicker than numpy's calls.
    """

    object_ids: tuple[str, ...]
    terms: tuple[str, ...]
    probabilities: list[float]  # per object
    contributions: list[list[float]]  # per object, per term

    def ranked(self) -> list[RankedObject]:
        """One :class:`RankedObject` per object, in the environment's order."""
        return [
            RankedObject(oid, p, dict(zip(self.terms, row, strict=True)))
            for oid, p, row in zip(
                self.object_ids, self.probabilities, self.contributions, strict=True
            )
        ]


@dataclass(frozen=True)
class SymbolTable:
    """Every plain symbol's score contribution phi_s(o; E)^T beta_s per object of one
    environment under one model: a column per symbol."""

    column: dict[str, int]
    scores: np.ndarray  # (n_objects, n_symbols)
    rows: list[list[float]]  # the same, as Python floats


def symbol_table(served: ServedModel, env: Environment) -> SymbolTable:
    """The per-symbol scores of ``env`` under ``served`` (computed once per model and environment).

    The literal model's score is linear in the symbols, so a plain description's scores are
    sums of these columns; the table is kept as long as both the model and ``env`` live.
    """
    table = served.symbol_tables.get(env)
    if table is None:
        symbols = served.model.lexicon_.symbols
        parts = served.model.explain(env, symbols)
        scores = np.column_stack([parts[s] for s in symbols])
        scores.setflags(write=False)
        table = SymbolTable({s: i for i, s in enumerate(symbols)}, scores, scores.tolist())
        served.symbol_tables[env] = table
    return table


def _softmax(scores: list[float]) -> list[float]:
    top = max(scores)
    e = [math.exp(s - top) for s in scores]
    total = math.fsum(e)
    return [x / total for x in e]


def _contributions(
    served: ServedModel, env: Environment, symbols: tuple[str, ...], relational: bool
) -> tuple[tuple[str, ...], list[list[float]]]:
    """Each term of the description once, and its contribution per object (per object, per term)."""
    if not relational:
        table = symbol_table(served, env)
        columns = [table.column[s] for s in symbols]
        return symbols, [[row[c] for c in columns] for row in table.rows]
    # explain() keys each term once: in "red next_to red" the word red is one term (the
    # referent's), the landmark's red acts through the relation term.
    parts = served.model.explain(env, symbols)
    return tuple(parts), np.column_stack(list(parts.values())).tolist()


def score(
    served: ServedModel, env: Environment, symbols: tuple[str, ...], listener: str = "literal"
) -> Scores:
    """Every object of ``env`` in its order, with P(o | D; E) and per-term contributions.

    ``symbols`` is a parsed description (``lexicon.parse``: each word once). The literal
    listener's probabilities are the softmax of the summed contributions, summed over the
    unique terms (one pass over the model); the pragmatic listener's are L1(o | D) of the RSA
    model built on it.
    """
    relations = served.model.lexicon_.relations
    relational = any(s in relations for s in symbols)
    terms, contributions = _contributions(served, env, symbols, relational)
    if listener == "pragmatic":
        probabilities = pragmatic_proba(served.model, env, symbols).tolist()
    else:
        probabilities = _softmax([math.fsum(row) for row in contributions])
    return Scores(env.object_ids, terms, probabilities, contributions)


def score_objects(
    served: ServedModel, env: Environment, symbols: tuple[str, ...], listener: str = "literal"
) -> list[RankedObject]:
    """:func:`score` as one :class:`RankedObject` per object, in the environment's order."""
    return score(served, env, symbols, listener).ranked()


# ----------------------------------------------------------------------------- scenes


def environment_from_scene(data: dict[str, Any]) -> Environment:
    """Build the scene in pybullet, render the head camera and extract its objects."""
    from sim.observe import observe_scene
    from sim.scene import SceneError, parse_scene

    try:
        scene = parse_scene(data)
    except SceneError as exc:
        raise IdentifyError(f"invalid scene: {exc}") from None
    observation = observe_scene(scene)
    if observation.environment is None:
        raise IdentifyError("no objects found in the scene as the camera sees it")
    return observation.environment


# ----------------------------------------------------------------------------- images


def _decode_base64(text: str, what: str) -> bytes:
    if "," in text[:100] and text.startswith("data:"):
        text = text.split(",", 1)[1]
    try:
        return base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        raise IdentifyError(
            f"{what} is not valid base64; send the file's bytes base64-encoded"
        ) from None


def _open_image(data: bytes, what: str, max_pixels: int) -> Image.Image:
    """Open an image after checking its pixel count from the header (no decompression bombs)."""
    try:
        image = Image.open(io.BytesIO(data))
    except Image.DecompressionBombError:  # Pillow refuses above 2 x MAX_IMAGE_PIXELS itself
        raise IdentifyError(
            f"{what} declares far too many pixels; at most {max_pixels} pixels are accepted"
        ) from None
    except (UnidentifiedImageError, OSError):
        raise IdentifyError(f"{what} cannot be decoded; send a PNG or JPEG") from None
    if image.format not in ("PNG", "JPEG"):
        raise IdentifyError(f"{what} is {image.format}; send a PNG or JPEG")
    width, height = image.size
    if width * height > max_pixels:
        raise IdentifyError(
            f"{what} is {width}x{height} pixels; at most {max_pixels} pixels are accepted"
        )
    try:
        image.load()
    except (OSError, Image.DecompressionBombError, ValueError):
        raise IdentifyError(
            f"{what} is truncated or corrupt; send a complete PNG or JPEG"
        ) from None
    return image


def _rgb(image: Image.Image) -> np.ndarray:
    return np.asarray(image.convert("RGB"), dtype=np.uint8)


def _masks_from_labels(labels: np.ndarray) -> tuple[list[str], list[np.ndarray]]:
    values = [int(v) for v in np.unique(labels) if v != 0]
    if not values:
        raise IdentifyError("the label mask has no labelled pixels (0 is background)")
    if len(values) > MAX_OBJECTS:
        raise IdentifyError(f"the label mask has {len(values)} labels; at most {MAX_OBJECTS}")
    return [f"o{v}" for v in values], [labels == v for v in values]


def _label_array(image: Image.Image) -> np.ndarray:
    array = np.asarray(image)
    if array.ndim == 3:  # colour-coded labels: one label per distinct colour
        flat = array.reshape(-1, array.shape[2]).astype(np.int64)
        codes = np.zeros(flat.shape[0], dtype=np.int64)
        for channel in range(flat.shape[1]):
            codes = codes * 256 + flat[:, channel]
        _, inverse = np.unique(codes, return_inverse=True)
        labels = inverse.reshape(array.shape[:2])
        background = labels[0, 0]
        return np.where(labels == background, 0, labels + 1)
    return array.astype(np.int64)


def _dominant_colour(lab: np.ndarray) -> np.ndarray:
    """The mean Lab colour of the most common coarse colour bin in the image's central half

    (the table top, in a table-top view; the centre keeps the floor around it out)."""
    h, w = lab.shape[:2]
    centre = lab[h // 4 : h - h // 4, w // 4 : w - w // 4].reshape(-1, 3)
    q = (centre // 8).astype(np.int32)
    codes = (q[:, 0] * 32 + q[:, 1]) * 32 + q[:, 2]
    mode = np.bincount(codes).argmax()
    return centre[codes == mode].mean(axis=0)


def _largest_region_hull(mask: np.ndarray) -> np.ndarray:
    """The convex hull of the largest connected region of ``mask``, slightly eroded."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8))
    if count < 2:
        return np.zeros(mask.shape, bool)
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    ys, xs = np.nonzero(labels == largest)
    hull = cv2.convexHull(np.column_stack([xs, ys]).astype(np.int32))
    filled = np.zeros(mask.shape, np.uint8)
    cv2.fillConvexPoly(filled, hull, 1)
    return cv2.erode(filled, np.ones((7, 7), np.uint8)).astype(bool)


def segment_2d(rgb: np.ndarray) -> list[np.ndarray]:
    """Objects of a table-top image, without depth: regions inside the table that differ from it.

    The table is the dominant colour; its largest region's convex hull bounds the search; pixels
    there far in colour from the table, grouped into connected regions, are the objects.
    """
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    distance = np.linalg.norm(lab - _dominant_colour(lab), axis=2)
    table = _largest_region_hull(distance < 12)
    if not table.any():
        table = np.ones(distance.shape, bool)
    foreground = ((distance > 25) & table).astype(np.uint8)
    foreground = cv2.morphologyEx(foreground, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(foreground)
    min_area = MIN_REGION_SHARE * rgb.shape[0] * rgb.shape[1]
    keep = [i for i in range(1, count) if stats[i, cv2.CC_STAT_AREA] >= min_area]
    keep.sort(key=lambda i: centroids[i][0])
    return [labels == i for i in keep[:MAX_OBJECTS]]


def _masks_from_depth(rgb: np.ndarray, depth_png: bytes, max_pixels: int) -> list[np.ndarray]:
    from sim.camera import HEAD_CAMERA, Frame
    from sim.perception import PerceptionError, extract_objects

    depth_image = _open_image(depth_png, "depth", max_pixels)
    depth = np.asarray(depth_image, dtype=np.float32) / 1000.0  # millimetres -> metres
    expected = (HEAD_CAMERA.height, HEAD_CAMERA.width)
    if depth.shape != expected or rgb.shape[:2] != expected:
        raise IdentifyError(
            f"depth needs the head camera's {expected[1]}x{expected[0]} image and a 16-bit depth "
            "PNG in millimetres of the same size"
        )
    depth = np.where(depth <= 0, HEAD_CAMERA.far, depth)
    frame = Frame(rgb, depth, np.full(expected, -1, np.int32), HEAD_CAMERA)
    try:
        return [o.mask for o in extract_objects(frame)]
    except PerceptionError as exc:
        raise IdentifyError(f"depth cannot be used: {exc}") from None


def environment_from_image(
    image_b64: str, labels_b64: str | None, depth_b64: str | None, max_pixels: int
) -> Environment:
    """An environment from a base64 image, segmented by labels, depth or 2D colour difference."""
    rgb = _rgb(_open_image(_decode_base64(image_b64, "image"), "image", max_pixels))
    if labels_b64 is not None:
        label_image = _open_image(_decode_base64(labels_b64, "labels"), "labels", max_pixels)
        labels = _label_array(label_image)
        if labels.shape != rgb.shape[:2]:
            raise IdentifyError(f"labels are {labels.shape[::-1]}, image is {rgb.shape[1::-1]}")
        ids, masks = _masks_from_labels(labels)
    else:
        if depth_b64 is not None:
            masks = _masks_from_depth(rgb, _decode_base64(depth_b64, "depth"), max_pixels)
        else:
            masks = segment_2d(rgb)
        ids = [f"o{i + 1}" for i in range(len(masks))]
    if not masks:
        raise IdentifyError("no objects found in the image; send a label mask or a clearer image")
    try:
        return Environment("image", tuple(ids), raw_features_2d(rgb, masks))
    except InvalidEnvironmentError as exc:
        raise IdentifyError(str(exc)) from None
