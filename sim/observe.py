"""See a scene as the robot does: build it, render the head camera, extract objects, name them.

Extraction never reads ground truth; only the naming step here compares the extracted masks with
the renderer's segmentation, to give each extracted object its block's id and to score extraction.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from backend.identification.environment import Environment
from sim.camera import HEAD_CAMERA, CameraSpec, Frame, render
from sim.perception import (
    DEFAULT_PARAMS,
    ExtractedObject,
    ExtractionParams,
    environment_from_objects,
    extract_objects,
)
from sim.scene import Scene
from sim.world import build_scene, physics_client

#: An extracted object is a block's if their mask IoU is at least this.
MATCH_IOU = 0.25
#: An object that covers this share of the visible pixels of two or more blocks merged them.
MERGE_COVER = 0.5


@dataclass
class Observation:
    """One frame of a scene, its extracted objects and their matching to the scene's blocks."""

    frame: Frame
    objects: list[ExtractedObject]
    environment: Environment | None  # None when nothing was extracted
    matches: dict[str, int]  # block id -> index into objects
    missed: list[str]  # blocks that no extracted object matched
    iou: dict[str, float]  # block id -> mask IoU with its matched object
    merged: dict[int, list[str]] = field(default_factory=dict)  # object index -> blocks it covers
    bodies: dict[str, int] = field(default_factory=dict)  # block id -> pybullet body id

    @property
    def object_ids(self) -> tuple[str, ...]:
        """The extracted objects' ids: the matched block's id, else x1, x2, ..."""
        return self.environment.object_ids if self.environment is not None else ()


@dataclass(frozen=True)
class Matching:
    """The result of matching extracted objects to blocks by mask overlap."""

    matches: dict[str, int]
    iou: dict[str, float]
    missed: list[str]
    merged: dict[int, list[str]]


def overlap_counts(
    frame: Frame, objects: list[ExtractedObject], bodies: dict[str, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intersections (blocks x objects), block pixel counts and object pixel counts."""
    block_ids = list(bodies)
    lookup = {body: i for i, body in enumerate(bodies.values())}
    seg = frame.segmentation
    block_index = np.full(seg.shape, len(block_ids), dtype=np.int64)  # "no block"
    for body, i in lookup.items():
        block_index[seg == body] = i
    block_pixels = np.bincount(block_index.ravel(), minlength=len(block_ids) + 1)[:-1]
    inter = np.zeros((len(block_ids), len(objects)), dtype=np.int64)
    for j, obj in enumerate(objects):
        inter[:, j] = np.bincount(block_index[obj.mask], minlength=len(block_ids) + 1)[:-1]
    object_pixels = np.array([int(o.mask.sum()) for o in objects], dtype=np.int64)
    return inter, block_pixels, object_pixels


def match_objects(frame: Frame, objects: list[ExtractedObject], bodies: dict[str, int]) -> Matching:
    """Match extracted objects to blocks one-to-one by maximal mask IoU with the segmentation."""
    block_ids = list(bodies)
    if not objects:
        return Matching({}, {}, block_ids, {})
    inter, block_pixels, object_pixels = overlap_counts(frame, objects, bodies)
    union = block_pixels[:, None] + object_pixels[None, :] - inter
    iou = np.where(union > 0, inter / np.maximum(union, 1), 0.0)
    rows, cols = linear_sum_assignment(-iou)
    matches, ious = {}, {}
    for r, c in zip(rows, cols, strict=True):
        if iou[r, c] >= MATCH_IOU:
            matches[block_ids[r]] = int(c)
            ious[block_ids[r]] = float(iou[r, c])
    cover = inter / np.maximum(block_pixels[:, None], 1)
    merged = {
        j: [block_ids[i] for i in np.nonzero(cover[:, j] >= MERGE_COVER)[0]]
        for j in range(len(objects))
        if np.count_nonzero(cover[:, j] >= MERGE_COVER) >= 2
    }
    missed = [b for b in block_ids if b not in matches]
    return Matching(matches, ious, missed, merged)


def object_ids_for(matching: Matching, n_objects: int) -> list[str]:
    """Each object's id: its matched block's id, or x1, x2, ... for objects matching no block."""
    by_object = {index: block for block, index in matching.matches.items()}
    ids, extra = [], 0
    for j in range(n_objects):
        if j in by_object:
            ids.append(by_object[j])
        else:
            extra += 1
            ids.append(f"x{extra}")
    return ids


def observe(
    client: int,
    scene: Scene,
    bodies: dict[str, int],
    camera: CameraSpec = HEAD_CAMERA,
    params: ExtractionParams = DEFAULT_PARAMS,
) -> Observation:
    """Render ``camera`` in a client where ``scene`` is built (``bodies``: block id -> body id)."""
    frame = render(client, camera)
    objects = extract_objects(frame, params)
    matching = match_objects(frame, objects, bodies)
    environment = None
    if objects:
        environment = environment_from_objects(
            frame,
            objects,
            scene.name or "scene",
            object_ids_for(matching, len(objects)),
            scene.category,
        )
    return Observation(
        frame=frame,
        objects=objects,
        environment=environment,
        matches=matching.matches,
        missed=matching.missed,
        iou=matching.iou,
        merged=matching.merged,
        bodies=dict(bodies),
    )


def observe_scene(
    scene: Scene,
    client: int | None = None,
    camera: CameraSpec = HEAD_CAMERA,
    seed: int = 0,
    bodies: dict[str, int] | None = None,
    params: ExtractionParams = DEFAULT_PARAMS,
) -> Observation:
    """Build ``scene`` (in a fresh DIRECT client if ``client`` is None), render, extract, match.

    With a ``client`` and ``bodies`` (block id -> body id) the scene is taken as already built
    there (e.g. with the robot beside the table); with a ``client`` alone it is built into it.
    """
    if client is None:
        with physics_client() as fresh:
            return observe(fresh, scene, build_scene(fresh, scene, seed), camera, params)
    if bodies is None:
        bodies = build_scene(client, scene, seed)
    return observe(client, scene, bodies, camera, params)
