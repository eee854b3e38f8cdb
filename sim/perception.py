"""Object extraction from one RGB-D frame, like the Object Recognition Kitchen's tabletop pipeline.

depth -> point cloud -> table plane (RANSAC on a subsampled cloud) -> points above the plane and
over the table top -> clusters (connected components of neighbouring pixels whose 3D points are
close) -> stacks split into their blocks (at a ledge, or where the colour changes along the
height) -> each object's convex hull in the image as its mask -> 2D and 3D features.

Ground truth is never read here: this module does not touch ``Frame.segmentation``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from backend.identification.environment import RAW_2D_FEATURES, RAW_3D_FEATURES, Environment
from backend.identification.features import raw_features_2d
from sim.camera import Frame


@dataclass(frozen=True)
class ExtractionParams:
    """Tuning of :func:`extract_objects` (metres unless noted)."""

    ransac_stride: int = 10  # subsample every n-th pixel along both axes for the plane fit
    ransac_iterations: int = 96
    plane_threshold: float = 0.006  # inlier distance to a candidate plane
    min_plane_fraction: float = 0.1  # a support plane holds at least this share of the subsample
    outline_tolerance: float = 0.005  # the table top's outline is simplified to this precision
    height_margin: float = 0.004  # object points lie at least this far above the table plane
    max_height: float = 0.5  # ... and at most this far (ignores things hanging over the table)
    region_margin: float = 0.01  # object points lie this far inside the table top's outline
    neighbour_distance: float = 0.008  # neighbouring pixels closer than this in 3D are connected
    min_cluster_pixels: int = 12  # smaller, isolated clusters are noise
    fragment_pixels: int = 40  # only clusters this large take in fragments
    attach_distance: float = 0.03  # a fragment joins an object it touches this close
    footprint_margin: float = 0.005  # a component on another's footprint (this wider) is part of it
    extrude_to_table: bool = True  # add each cluster's footprint on the plane to its hull
    exclude_others: bool = True  # leave pixels of other objects out of each hull mask
    split_stacks: bool = True  # split a cluster at a ledge into the blocks of a stack
    flat_tolerance: float = 0.0005  # a pixel is on a horizontal face if its neighbours above
    # and below in the image are this close in height
    min_ledge_pixels: int = 10  # a horizontal level of a cluster has at least this many pixels
    level_gap: float = 0.002  # horizontal pixels this far apart in height are different levels
    level_width: float = 0.001  # a level's pixels lie within this height window
    min_step: float = 0.008  # a ledge lies at least this far below the next level up
    ledge_margin: float = 0.0002  # points this far above a ledge belong to the block on it
    split_by_colour: bool = True  # split a cluster where its colour changes along its height
    colour_distance: float = 0.03  # chromaticity change (r, g / (r + g + b)) that splits
    colour_contrast: float = 3.0  # ... and how many times the two parts' spread it must be
    colour_min_pixels: int = 8  # each part of a colour cut has this many sampled pixels
    colour_stride: int = 3  # the colour cut looks at every n-th object pixel along the rows
    seed: int = 0  # RANSAC's random stream


DEFAULT_PARAMS = ExtractionParams()


@dataclass(frozen=True)
class TablePlane:
    """The support plane in camera coordinates: normal . X + offset = 0, normal towards camera."""

    normal: np.ndarray  # (3,) unit
    offset: float  # distance from the camera centre to the plane
    # (K, 2) convex outline of the table top's inliers in the plane basis, counter-clockwise
    outline: np.ndarray
    basis: np.ndarray  # (2, 3) orthonormal in-plane axes

    def heights(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of camera-frame points above the plane, shape (N,)."""
        return _transform(points, self.normal) + self.offset

    def inside_outline(self, points: np.ndarray, margin: float) -> np.ndarray:
        """Whether camera-frame points lie over the outline shrunk by ``margin``, (N,) bool."""
        flat = _transform(points, self.basis.T)
        start = self.outline
        edge = np.roll(self.outline, -1, axis=0) - start
        inward = np.column_stack([-edge[:, 1], edge[:, 0]])
        inward /= np.linalg.norm(inward, axis=1, keepdims=True)
        # Signed distance to every edge line, positive inside: (N, K), without BLAS.
        limit = np.sum(start * inward, axis=1) + margin
        signed = flat[:, 0, None] * inward[:, 0] + flat[:, 1, None] * inward[:, 1]
        return np.all(signed >= limit, axis=1)


@dataclass
class ExtractedObject:
    """One object found in a frame."""

    mask: np.ndarray  # (H, W) bool: convex hull of the projected cluster, minus other objects
    points: np.ndarray  # (N, 3) world-frame points of the cluster's pixels
    features_3d: np.ndarray  # (len(RAW_3D_FEATURES),)
    pixels: np.ndarray = field(repr=False)  # (N, 2) the cluster's pixels as (column, row)

    @property
    def centroid(self) -> np.ndarray:
        """The object's centre in the world frame (footprint centre at half its height)."""
        names = RAW_3D_FEATURES
        return self.features_3d[[names.index(f"centroid_{a}") for a in "xyz"]]


def _transform(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``points @ matrix`` for (N, 3) points, by broadcasting instead of BLAS.

    OpenBLAS wakes its thread pool for these tall, thin products, which costs milliseconds on a
    busy machine; three fused passes over the points take microseconds.
    """
    m = np.asarray(matrix, dtype=points.dtype)
    if m.ndim == 1:
        return points[:, 0] * m[0] + points[:, 1] * m[1] + points[:, 2] * m[2]
    return points[:, 0, None] * m[0] + points[:, 1, None] * m[1] + points[:, 2, None] * m[2]


class PerceptionError(ValueError):
    """A frame cannot be processed (wrong shapes or types)."""


def _camera_rays(frame: Frame, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
    f, cam = frame.camera.focal_px, frame.camera
    return np.column_stack(
        [(us + 0.5 - cam.width / 2) / f, (vs + 0.5 - cam.height / 2) / f, np.ones(us.shape)]
    )


def _ransac_plane(
    points: np.ndarray, rng: np.random.Generator, params: ExtractionParams
) -> tuple[np.ndarray, float, np.ndarray] | None:
    """The supported plane nearest the camera (normal, offset, inliers) by one vectorised RANSAC.

    Every hypothesis (a plane through three random points) is scored at once; of those holding at
    least ``min_plane_fraction`` of the points, the one nearest the camera centre wins (the table,
    not the floor), refined by least squares on its inliers.
    """
    if points.shape[0] < 3:
        return None
    samples = points[rng.integers(points.shape[0], size=(params.ransac_iterations, 3))]
    normals = np.cross(samples[:, 1] - samples[:, 0], samples[:, 2] - samples[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    keep = lengths > 1e-9
    normals = normals[keep] / lengths[keep, None]
    offsets = -np.einsum("kd,kd->k", normals, samples[keep, 0])
    # Hypotheses are scored on every 4th point; the winner is refined on all of them.
    scored = points[::4]
    counts = np.count_nonzero(
        np.abs(_transform(scored, normals.T) + offsets) < params.plane_threshold, axis=0
    )
    supported = np.nonzero(counts >= params.min_plane_fraction * scored.shape[0])[0]
    if supported.size == 0:
        return None
    best = supported[np.argmin(np.abs(offsets[supported]))]
    normal, offset = normals[best].astype(np.float64), float(offsets[best])
    points = points.astype(np.float64)
    for _ in range(2):
        inliers = np.abs(_transform(points, normal) + offset) < params.plane_threshold
        centre = points[inliers].mean(axis=0)
        normal = np.linalg.svd(points[inliers] - centre, full_matrices=False)[2][2]
        offset = -float(normal @ centre)
    if offset < 0:  # orient the normal towards the camera centre
        normal, offset = -normal, -offset
    return normal, offset, np.abs(_transform(points, normal) + offset) < params.plane_threshold


def _plane_basis(normal: np.ndarray) -> np.ndarray:
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    return np.vstack([e1, np.cross(normal, e1)])


def fit_table_plane(frame: Frame, params: ExtractionParams = DEFAULT_PARAMS) -> TablePlane | None:
    """The table plane: of the large planes in a subsampled cloud, the one nearest the camera."""
    step = params.ransac_stride
    grid = frame.valid_depth()[::step, ::step]
    vs, us = np.nonzero(grid)
    vs, us = vs * step, us * step
    points = _camera_rays(frame, us, vs).astype(np.float32) * frame.depth[vs, us, None]
    found = _ransac_plane(points, np.random.default_rng(params.seed), params)
    if found is None:
        return None
    normal, offset, inliers = found
    top = _table_top_cells(grid, inliers)
    if top.sum() < 3:
        return None
    basis = _plane_basis(normal)
    flat = _transform(points[top], basis.T).astype(np.float32)
    hull = cv2.approxPolyDP(cv2.convexHull(flat), params.outline_tolerance, closed=True)
    hull = hull.reshape(-1, 2).astype(np.float64)
    if _signed_area(hull) < 0:
        hull = hull[::-1]
    return TablePlane(normal=normal, offset=offset, outline=hull, basis=basis)


def _table_top_cells(grid: np.ndarray, inliers: np.ndarray) -> np.ndarray:
    """Which plane inliers form the table top: the largest blob of the eroded inlier grid.

    Other surfaces cross the plane too (a robot arm's side beside the table, a leg), each in a
    band one or two grid cells thin; eroding the grid of inliers removes those bands, so they
    cannot stretch the table top's outline.
    """
    image = np.zeros(grid.shape, dtype=np.uint8)
    image[grid] = inliers
    eroded = cv2.erode(image, np.ones((3, 3), np.uint8))
    count, labels, stats, _ = cv2.connectedComponentsWithStats(eroded, connectivity=4)
    if count < 2:
        return np.zeros(inliers.shape, dtype=bool)
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return (labels == largest)[grid]


def _signed_area(polygon: np.ndarray) -> float:
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _foreground(
    frame: Frame, plane: TablePlane, params: ExtractionParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pixels (us, vs), camera points (float32) and heights of everything above the table top."""
    cam = frame.camera
    f = cam.focal_px
    a, b, c = (float(v) for v in plane.normal)
    # n . X = depth * (a u' + b v' + c) with u', v' the normalised image coordinates.
    col = np.float32(a / f) * (
        np.arange(cam.width, dtype=np.float32) + np.float32(0.5 - cam.width / 2)
    )
    row = np.float32(b / f) * (
        np.arange(cam.height, dtype=np.float32) + np.float32(0.5 - cam.height / 2)
    ) + np.float32(c)
    heights = frame.depth * (row[:, None] + col[None, :])
    heights += np.float32(plane.offset)
    above = heights > params.height_margin
    above &= heights < params.max_height
    above &= frame.depth < np.float32(cam.far * 0.999)
    vs, us = np.nonzero(above)
    z = frame.depth[vs, us]
    points = np.empty((us.size, 3), dtype=np.float32)
    points[:, 0] = (us + np.float32(0.5 - cam.width / 2)) * np.float32(1 / f) * z
    points[:, 1] = (vs + np.float32(0.5 - cam.height / 2)) * np.float32(1 / f) * z
    points[:, 2] = z
    inside = plane.inside_outline(points, params.region_margin)
    return us[inside], vs[inside], points[inside], heights[vs[inside], us[inside]]


def _neighbour_edges(
    shape: tuple[int, int], us: np.ndarray, vs: np.ndarray, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs of 8-neighbouring pixels (indices into us/vs) and their points' squared distances."""
    index = np.full(shape, -1, dtype=np.int32)
    index[vs, us] = np.arange(us.size, dtype=np.int32)
    sources, targets = [], []
    for dv, du in ((0, 1), (1, 0), (1, 1), (1, -1)):
        nv, nu = vs + dv, us + du
        ok = (nv < shape[0]) & (nu >= 0) & (nu < shape[1])
        src = np.nonzero(ok)[0]
        dst = index[nv[ok], nu[ok]]
        linked = dst >= 0
        sources.append(src[linked])
        targets.append(dst[linked])
    src, dst = np.concatenate(sources), np.concatenate(targets)
    return src, dst, np.sum((points[src] - points[dst]) ** 2, axis=1)


def _cluster_labels(
    shape: tuple[int, int],
    us: np.ndarray,
    vs: np.ndarray,
    points: np.ndarray,
    plane: TablePlane,
    params: ExtractionParams,
) -> np.ndarray:
    """Cluster label of every pixel (-1: noise): components of pixels whose points are close.

    Pixels on a face seen at a grazing angle are far apart in 3D and can form fragments of their
    own. A component that touches a larger one within ``attach_distance`` and stands on its
    footprint joins it: the sides of a block seen edge-on do, another block never does (blocks
    are at least 1 cm apart). Left alone, a component is an object if it has
    ``min_cluster_pixels`` pixels (a 1 cm cube far away has about 20) and is not a thin strip.
    """
    src, dst, dist2 = _neighbour_edges(shape, us, vs, points)
    close = dist2 < params.neighbour_distance**2
    graph = coo_matrix(
        (np.ones(int(close.sum()), dtype=np.int8), (src[close], dst[close])),
        shape=(us.size, us.size),
    )
    labels = connected_components(graph, directed=False)[1]
    counts = np.bincount(labels)
    near = (labels[src] != labels[dst]) & (dist2 < params.attach_distance**2)
    strip = _strips(labels, counts, us, vs)
    small = (counts < params.fragment_pixels) | strip
    stands_alone = ~strip & (counts >= params.min_cluster_pixels)
    adopt = np.where(stands_alone, np.arange(counts.size), -1)
    # Candidate pairs (fragment, host), the host the larger one, in order of nearest contact.
    a, b, d2 = labels[src[near]], labels[dst[near]], dist2[near]
    swap = counts[a] > counts[b]
    order = np.argsort(d2)
    fragment, host = np.where(swap, b, a)[order], np.where(swap, a, b)[order]
    _, first = np.unique(fragment * counts.size + host, return_index=True)
    flat = _transform(points, plane.basis.T).astype(np.float32) if first.size else points
    for _ in range(3):  # a fragment may touch its block only through another fragment
        if not _attach_fragments(
            labels, flat, fragment, host, np.sort(first), small, adopt, params
        ):
            break
    return adopt[labels]


def _root(adopt: np.ndarray, label: int) -> int:
    """The component ``label`` ends up in, following adoptions (-1: noise)."""
    while adopt[label] >= 0 and adopt[label] != label:
        label = int(adopt[label])
    return int(adopt[label])


def _attach_fragments(
    labels: np.ndarray,
    flat: np.ndarray,
    fragment: np.ndarray,
    host: np.ndarray,
    pairs: np.ndarray,
    small: np.ndarray,
    adopt: np.ndarray,
    params: ExtractionParams,
) -> bool:
    """One pass over the touching pairs, attaching fragments in place; whether any changed."""
    changed = False
    for k in pairs:
        frag, hst = int(fragment[k]), _root(adopt, int(host[k]))
        if hst < 0 or hst == frag or small[hst] or adopt[frag] not in (frag, -1):
            continue
        if _on_footprint(flat[labels == frag], flat[labels == hst], params):
            adopt[frag] = hst
            changed = True
    return changed


def _on_footprint(part: np.ndarray, whole: np.ndarray, params: ExtractionParams) -> bool:
    """Whether ``part``'s footprint lies on ``whole``'s (its minimum-area rectangle, widened)."""
    if whole.shape[0] < 3:
        return False
    centre, (w, h), angle = cv2.minAreaRect(whole)
    margin = 2 * params.footprint_margin
    corners = cv2.boxPoints((centre, (w + margin, h + margin), angle)).astype(np.float64)
    edge = np.roll(corners, -1, axis=0) - corners
    rel = part[:, None, :].astype(np.float64) - corners[None]
    cross = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]
    inside = np.all(cross >= 0, axis=1) | np.all(cross <= 0, axis=1)
    return bool(inside.mean() >= 0.9)


@dataclass(frozen=True)
class Layers:
    """Per point: the height of what its object stands on and that support's label (-1: table)."""

    floors: np.ndarray  # (N,) metres above the table plane
    supports: np.ndarray  # (N,) cluster label of the block below, -1 on the table


def _flat_pixels(
    shape: tuple[int, int], us: np.ndarray, vs: np.ndarray, heights: np.ndarray, tolerance: float
) -> np.ndarray:
    """Which pixels lie on a horizontal face: their neighbours above and below in the image are
    at the same height (on a side face the height changes by millimetres from row to row)."""
    image = np.full(shape, np.nan, dtype=np.float32)
    image[vs, us] = heights
    above = image[np.maximum(vs - 1, 0), us]
    below = image[np.minimum(vs + 1, shape[0] - 1), us]
    return (np.abs(above - heights) < tolerance) & (np.abs(below - heights) < tolerance)


def _levels(flat_heights: np.ndarray, params: ExtractionParams) -> list[float]:
    """The heights of a cluster's horizontal faces, lowest first.

    A horizontal face is flat to a fraction of a millimetre; a side face seen at a grazing angle
    can pass the flatness test pixel by pixel, but its heights creep up row by row. So a level
    is the densest ``level_width`` window of a group of horizontal pixels (gaps of
    ``level_gap`` part the groups) holding ``min_ledge_pixels`` or more, kept if it lies
    ``min_step`` above the last level; its height is that window's median.
    """
    ordered = np.sort(flat_heights)
    dense = np.searchsorted(ordered, ordered + params.level_width, side="right")
    dense -= np.arange(ordered.size)
    cuts = np.nonzero(np.diff(ordered) >= params.level_gap)[0] + 1
    levels: list[float] = []
    for start, stop in zip(np.r_[0, cuts], np.r_[cuts, ordered.size], strict=True):
        best = start + int(np.argmax(dense[start:stop]))
        if dense[best] < params.min_ledge_pixels:
            continue
        height = float(ordered[best + dense[best] // 2])  # the window's median
        if not levels or height - levels[-1] >= params.min_step:
            levels.append(height)
    return levels


def _stack_candidates(labels: np.ndarray, heights: np.ndarray, min_step: float) -> np.ndarray:
    """Labels whose horizontal pixels (``labels``, ``heights``) span ``min_step`` or more."""
    if labels.size == 0:
        return labels
    order = np.argsort(labels, kind="stable")
    ordered, values = labels[order], heights[order]
    starts = np.concatenate([[0], np.nonzero(np.diff(ordered))[0] + 1])
    spans = np.maximum.reduceat(values, starts) - np.minimum.reduceat(values, starts)
    return ordered[starts][spans >= min_step]


def _split_stacks(
    shape: tuple[int, int],
    us: np.ndarray,
    vs: np.ndarray,
    heights: np.ndarray,
    labels: np.ndarray,
    params: ExtractionParams,
) -> tuple[np.ndarray, Layers]:
    """Split clusters that are stacks of blocks at their ledges; new labels and the layers.

    A block on a bigger one leaves a ledge: part of the lower block's top face, a horizontal
    level below the cluster's top. The points above a ledge are the upper block's. Blocks apart
    never share a cluster, so a cluster with two levels is a stack. A block that covers its
    support's top face, or all of it the camera sees but a ledge narrower than about 2 mm (one
    pixel), leaves no level; only a change of colour can split it (:func:`_split_by_colour`).
    """
    labels = labels.copy()
    floors = np.zeros(labels.size)
    supports = np.full(labels.size, -1, dtype=labels.dtype)
    flat = _flat_pixels(shape, us, vs, heights, params.flat_tolerance) & (labels >= 0)
    next_label = int(labels.max()) + 1
    for label in _stack_candidates(labels[flat], heights[flat], params.min_step):
        members = np.nonzero(labels == label)[0]
        below = int(label)
        for ledge in _levels(heights[members[flat[members]]], params)[:-1]:
            above = heights[members] > ledge + params.ledge_margin
            upper, lower = members[above], members[~above]
            if upper.size < params.min_cluster_pixels or lower.size < params.min_cluster_pixels:
                continue
            labels[upper], floors[upper], supports[upper] = next_label, ledge, below
            members, below = upper, next_label
            next_label += 1
    return labels, Layers(floors, supports)


def _split_by_colour(
    rgb: np.ndarray, heights: np.ndarray, labels: np.ndarray, layers: Layers,
    params: ExtractionParams,
) -> tuple[np.ndarray, Layers]:
    """Split clusters whose colour changes along their height into the blocks of a stack.

    One block's faces differ in shading, not in chromaticity (r, g over r + g + b); two blocks
    of different colours differ in it. A cluster is cut at the height where the mean
    chromaticity below and above differ most, if they differ by ``colour_distance`` (and by
    ``colour_contrast`` times their spread); this finds stacks with no ledge to see.
    """
    labels, floors, supports = labels.copy(), layers.floors.copy(), layers.supports.copy()
    # Every few pixels along the rows tell the colours apart as well as all of them do.
    sample = slice(None, None, params.colour_stride)
    pixels = rgb[sample].astype(np.float32)
    chroma = (pixels[:, :2] + 1.0) / (pixels.sum(axis=1, keepdims=True) + 3.0)
    sampled_heights = heights[sample]
    look = np.arange(sampled_heights.size)  # sampled points whose clusters may still be cut
    next_label = int(labels.max()) + 1
    for _ in range(3):  # a three-block stack needs two cuts; only the parts cut are looked at
        sampled = labels[sample]
        cuts = _colour_cuts(
            chroma[look], sampled_heights[look], sampled[look], floors[sample][look], params
        )
        for label, cut in cuts:
            upper = (labels == label) & (heights > cut)
            labels[upper], floors[upper], supports[upper] = next_label, cut, label
            next_label += 1
        if not cuts:
            break
        parts = [label for label, _ in cuts] + list(range(next_label - len(cuts), next_label))
        look = np.nonzero(np.isin(labels[sample], parts))[0]
    return labels, Layers(floors, supports)


def _colour_cuts(
    chroma: np.ndarray, heights: np.ndarray, labels: np.ndarray, floors: np.ndarray,
    params: ExtractionParams,
) -> list[tuple[int, float]]:
    """(label, height) of each cluster's colour cut, all clusters at once (see the caller)."""
    kept = np.nonzero(labels >= 0)[0]
    if kept.size == 0:
        return []
    order = kept[np.argsort(labels[kept] + heights[kept].astype(np.float64))]  # heights < 1 m
    lab, h, c = labels[order], heights[order].astype(np.float64), chroma[order].astype(np.float64)
    starts = np.concatenate([[0], np.nonzero(np.diff(lab))[0] + 1])
    counts = np.diff(np.append(starts, lab.size))
    segment = np.repeat(np.arange(starts.size), counts)
    first, n = starts[segment], counts[segment]
    below = np.arange(lab.size) - first + 1  # points at or below each point, in its cluster
    sums = np.vstack([np.zeros((1, 4)), np.cumsum(np.hstack([c, c * c]), axis=0)])
    low = sums[np.arange(lab.size) + 1] - sums[first]
    high = sums[first + n] - sums[first] - low
    above = np.maximum(n - below, 1)[:, None]
    mean_low, mean_high = low[:, :2] / below[:, None], high[:, :2] / above
    spread = (low[:, 2:] / below[:, None] - mean_low**2).sum(axis=1)
    spread += (high[:, 2:] / above - mean_high**2).sum(axis=1)
    distance = np.linalg.norm(mean_high - mean_low, axis=1)
    top = np.maximum.reduceat(h, starts)[segment]
    usable = (below >= params.colour_min_pixels) & (n - below >= params.colour_min_pixels)
    usable &= (h - floors[order] >= params.min_step) & (top - h >= params.min_step)
    usable &= distance >= params.colour_contrast * np.sqrt(np.maximum(spread, 0.0) + 1e-4)
    score = np.where(usable, distance, -1.0)
    best = np.maximum.reduceat(score, starts)
    cuts = []
    for s in np.nonzero(best >= params.colour_distance)[0]:
        at = starts[s] + int(np.argmax(score[starts[s] : starts[s] + counts[s]]))
        cuts.append((int(lab[at]), float(h[at])))
    return cuts


def _strips(labels: np.ndarray, counts: np.ndarray, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """Which components are thin strips: about as many pixels as their bounding box is long.

    A block seen whole fills its box (even a 1 cm x 12 cm bar has a few pixels per row); the
    leftover column of a face seen edge-on does not.
    """
    order = np.argsort(labels, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    u, v = us[order], vs[order]
    width = np.maximum.reduceat(u, starts) - np.minimum.reduceat(u, starts) + 1
    height = np.maximum.reduceat(v, starts) - np.minimum.reduceat(v, starts) + 1
    return counts < 2.5 * np.maximum(width, height)


def _hull_mask(
    label_image: np.ndarray, image_points: np.ndarray, own: int, exclude_others: bool
) -> np.ndarray:
    """Filled convex hull of image points (pixel-centre coordinates), (H, W) bool.

    With ``exclude_others`` the pixels that another cluster occupies are left out: where a block
    in front hides part of this one, the hull of the visible part would otherwise cover it.
    """
    shift = 4
    hull = cv2.convexHull(np.round((image_points - 0.5) * (1 << shift)).astype(np.int32))
    corner = np.maximum(hull.reshape(-1, 2).min(axis=0) >> shift, 0)
    height, width = label_image.shape
    stop = np.minimum((hull.reshape(-1, 2).max(axis=0) >> shift) + 2, (width, height))
    window = np.zeros((stop[1] - corner[1], stop[0] - corner[0]), dtype=np.uint8)
    offset = (-int(corner[0]) << shift, -int(corner[1]) << shift)
    cv2.fillConvexPoly(window, hull + np.array(offset, dtype=np.int32), 1, cv2.LINE_8, shift)
    inside = window.astype(bool)
    if exclude_others:
        labels = label_image[corner[1] : stop[1], corner[0] : stop[0]]
        inside &= (labels < 0) | (labels == own)
    mask = np.zeros((height, width), dtype=bool)
    mask[corner[1] : stop[1], corner[0] : stop[0]] = inside
    return mask


def _footprint_pixels(
    frame: Frame,
    points: np.ndarray,
    heights: np.ndarray,
    labels: np.ndarray,
    layers: Layers,
    label_image: np.ndarray,
    plane: TablePlane,
) -> tuple[np.ndarray, np.ndarray]:
    """Image points of every point dropped onto what it stands on, and whether each may join
    its hull.

    A point drops onto the table, or in a stack onto the top of the block below. A dropped point
    may join its own cluster's hull where the image shows the table (the bottom few millimetres
    of a block, under ``height_margin``), the cluster itself or its support, not where another
    cluster stands in front of it.
    """
    cam = frame.camera
    feet = points - (heights - layers.floors)[:, None] * plane.normal
    uv = feet[:, :2] / feet[:, 2:3] * cam.focal_px + np.array([cam.width / 2, cam.height / 2])
    cols = np.clip(uv[:, 0].astype(np.int64), 0, cam.width - 1)
    rows = np.clip(uv[:, 1].astype(np.int64), 0, cam.height - 1)
    seen = label_image[rows, cols]
    return uv, (seen == -1) | (seen == labels) | (seen == layers.supports)


def _row_extremes(us: np.ndarray, vs: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Indices of the leftmost and rightmost pixel of each (cluster, row): all a hull needs."""
    order = np.lexsort((us, vs, labels))
    key = labels[order] * (vs.max() + 1) + vs[order]
    starts = np.nonzero(np.diff(key, prepend=key[0] - 1))[0]
    ends = np.append(starts[1:], key.size) - 1
    return np.unique(np.concatenate([order[starts], order[ends]]))


def _features_3d(world: np.ndarray, heights: np.ndarray, floor: float = 0.0) -> np.ndarray:
    """height_3d, extent_long, extent_short, volume, centroid_x/y/z from world-frame points.

    ``floor`` is the height above the table of the surface the object stands on (the top of
    the block below it in a stack): the volume and the centroid are the object's own, while
    ``height_3d`` stays the highest point above the table.
    """
    height = float(heights.max())
    own = height - floor
    (cx, cy), (w, h), _ = cv2.minAreaRect(world[:, :2].astype(np.float32))
    long_side, short_side = max(w, h), min(w, h)
    table = float(np.mean(world[:, 2] - heights))
    volume = long_side * short_side * own
    return np.array([height, long_side, short_side, volume, cx, cy, table + floor + own / 2])


def _check_frame(frame: Frame) -> None:
    h, w = frame.camera.height, frame.camera.width
    if frame.depth.shape != (h, w) or frame.rgb.shape != (h, w, 3) or frame.rgb.dtype != np.uint8:
        raise PerceptionError(
            f"frame must hold an ({h}, {w}, 3) uint8 image and an ({h}, {w}) depth map, got "
            f"{frame.rgb.shape} {frame.rgb.dtype} and {frame.depth.shape}"
        )


def _groups(labels: np.ndarray) -> list[np.ndarray]:
    """Indices of each cluster's members (labels >= 0), one array per label in label order."""
    order = np.argsort(labels, kind="stable")
    counts = np.bincount(labels + 1)  # counts[0]: noise
    bounds = np.cumsum(counts)
    return [order[bounds[k] : bounds[k + 1]] for k in range(counts.size - 1) if counts[k + 1]]


def extract_objects(
    frame: Frame, params: ExtractionParams = DEFAULT_PARAMS
) -> list[ExtractedObject]:
    """The objects standing on the table in ``frame``, sorted left to right in the image."""
    _check_frame(frame)
    plane = fit_table_plane(frame, params)
    if plane is None:
        return []
    us, vs, points, heights = _foreground(frame, plane, params)
    if us.size == 0:
        return []
    shape = frame.depth.shape
    labels = _cluster_labels(shape, us, vs, points, plane, params)
    layers = Layers(np.zeros(labels.size), np.full(labels.size, -1, dtype=labels.dtype))
    if params.split_stacks:
        labels, layers = _split_stacks(shape, us, vs, heights, labels, params)
    if params.split_by_colour:
        labels, layers = _split_by_colour(frame.rgb[vs, us], heights, labels, layers, params)
    # -1: no object (table, background); -2: noise, which is not the table either.
    label_image = np.full(shape, -1, dtype=np.int64)
    label_image[vs, us] = np.where(labels >= 0, labels, -2)
    hull_points = np.column_stack([us, vs]) + 0.5
    extreme = _row_extremes(us, vs, labels)
    hull_points, hull_labels = hull_points[extreme], labels[extreme]
    if params.extrude_to_table:
        feet, usable = _footprint_pixels(
            frame, points, heights, labels, layers, label_image, plane
        )
        hull_points = np.vstack([hull_points, feet[usable]])
        hull_labels = np.concatenate([hull_labels, labels[usable]])
    to_world = frame.camera_to_world()
    world = _transform(points, to_world[:3, :3].T) + to_world[:3, 3]
    hull_groups = _groups(hull_labels)
    objects = [
        ExtractedObject(
            mask=_hull_mask(
                label_image,
                hull_points[hull_members],
                int(labels[members[0]]),
                params.exclude_others,
            ),
            points=world[members],
            features_3d=_features_3d(
                world[members], heights[members].astype(np.float64), layers.floors[members[0]]
            ),
            pixels=np.column_stack([us[members], vs[members]]),
        )
        for members, hull_members in zip(_groups(labels), hull_groups, strict=True)
    ]
    objects.sort(key=lambda o: float(o.pixels[:, 0].mean()))
    return objects


def environment_from_objects(
    frame: Frame,
    objects: list[ExtractedObject],
    name: str,
    object_ids: list[str] | tuple[str, ...],
    category: int | None = None,
    include_3d: bool = True,
) -> Environment:
    """An :class:`Environment` of the extracted objects: raw 2D features (+ 3D features)."""
    if len(object_ids) != len(objects):
        raise PerceptionError(f"{len(objects)} objects but {len(object_ids)} ids")
    features = raw_features_2d(frame.rgb, [o.mask for o in objects])
    names: tuple[str, ...] = RAW_2D_FEATURES
    if include_3d:
        features = np.hstack([features, np.array([o.features_3d for o in objects])])
        names = RAW_2D_FEATURES + RAW_3D_FEATURES
    return Environment(name, tuple(object_ids), features, names, category)
