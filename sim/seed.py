"""The seed dataset: the 22 paper environments and the 6 relational ones as the robot sees them,
and the synthetic crowd.

:func:`build_seed` observes every scene of both sets (:data:`SEED_SETS`) with
:func:`sim.observe.observe_scene` (rendered head-camera image, objects extracted from RGB-D, their
2D + 3D features; no ground truth in the features), runs the simulated crowd (:mod:`sim.crowd`)
on the committed descriptions of each set (:mod:`sim.descriptions`), and builds the
:class:`~backend.identification.dataset.Dataset` of 6,600 plain + 520 relational synthetic
identifications in 28 environments (category 6 = relational). Selections of blocks the
extraction missed are dropped, and so is an identification left empty by that; the counts, per
set and in all, are in :attr:`SeedBuild.report`.

:func:`load_seed_dataset` and :func:`seed_observations` cache the result under
``<data_dir>/seed/``: ``dataset.json`` (the dataset file format, readable by
``deixis evaluate --data``, plus ``content_hash``, ``synthetic`` and ``report``),
``images/<env>.png`` (the camera image) and ``masks/<env>/<object id>.png`` (one 0/255 mask
per extracted object). The content hash covers the scene files, the descriptions files and the
simulator and feature code that produces the data, so the cache is rebuilt whenever any of them
changes.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image
from tqdm import tqdm

from backend.identification.dataset import Dataset, Identification
from backend.identification.environment import Environment
from sim.crowd import CROWD_SEED, crowd_identifications, relational_crowd_identifications
from sim.descriptions import (
    DESCRIPTIONS_PATH,
    RELATIONAL_DESCRIPTIONS_PATH,
    Description,
    load_descriptions,
    relational_scene_paths,
)
from sim.scene import Scene, load_scene, paper_scene_paths

SEED_FORMAT = "deixis.seed-dataset"
SEED_VERSION = 2
_SIM_DIR = Path(__file__).resolve().parent
#: Code whose output is in the seed data: a change to any of these rebuilds the cache.
_HASHED_CODE = ("scene.py", "world.py", "camera.py", "perception.py", "observe.py",
                "descriptions.py", "crowd.py", "seed.py")
_HASHED_BACKEND = ("backend/identification/features.py", "backend/identification/environment.py")

Crowd = Callable[[Mapping[str, Scene], Mapping[str, Sequence[Description]]], list[Identification]]


@dataclass(frozen=True)
class SeedSet:
    """One part of the seed data: its scenes, its descriptions file and the crowd that reads it."""

    name: str
    scene_paths: Callable[[], list[Path]]
    descriptions_path: Path
    crowd: Crowd

    def descriptions(self) -> dict[str, list[Description]]:
        """The set's committed descriptions by environment (validated against the lexicon)."""
        return load_descriptions(self.descriptions_path)


def seed_sets() -> tuple[SeedSet, ...]:
    """The paper set (22 environments, plain words) and the relational set (r1-r6, category 6).

    A function, not a constant, so that the descriptions paths can be patched (tests)."""
    return (
        SeedSet("paper", paper_scene_paths, DESCRIPTIONS_PATH, crowd_identifications),
        SeedSet("relational", relational_scene_paths, RELATIONAL_DESCRIPTIONS_PATH,
                relational_crowd_identifications),
    )


#: The names of the seed sets, in build order.
SEED_SETS = ("paper", "relational")


class SeedDataError(RuntimeError):
    """The seed data cannot be built or read; the message says why and what to do."""


@dataclass(frozen=True)
class SeedObservation:
    """One seed environment as seen by the head camera, for display (e.g. the game)."""

    name: str
    category: int | None
    image_png: bytes  # the camera image, PNG
    object_ids: tuple[str, ...]  # extracted objects, named after their blocks (x1, ... if none)
    masks: tuple[np.ndarray, ...]  # one (H, W) bool mask per object, in object_ids order
    environment: Environment  # the same objects with their raw 2D + 3D features
    missed: tuple[str, ...] = ()  # blocks the extraction did not find
    seed_set: str = "paper"  # which of SEED_SETS it belongs to


@dataclass
class SeedBuild:
    """The built seed data: the dataset, the observations and what was dropped."""

    dataset: Dataset
    observations: list[SeedObservation]
    report: dict[str, Any] = field(default_factory=dict)


def content_hash() -> str:
    """SHA-256 of everything the seed data is made from (scenes, descriptions, simulator code)."""
    digest = hashlib.sha256(f"{SEED_FORMAT}/{SEED_VERSION}/{CROWD_SEED}".encode())
    data_files = [f for s in seed_sets() for f in (*s.scene_paths(), s.descriptions_path)]
    files = [*data_files, *(_SIM_DIR / f for f in _HASHED_CODE),
             *(_SIM_DIR.parent / f for f in _HASHED_BACKEND)]
    for path in files:
        if path.exists():
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def _png(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG", optimize=False, compress_level=6)
    return buffer.getvalue()


def observe_seed_scene(scene: Scene, seed_set: str = "paper") -> SeedObservation:
    """Render and extract one scene (a fresh headless pybullet client)."""
    from sim.observe import observe_scene  # pybullet is imported only when observing

    obs = observe_scene(scene)
    if obs.environment is None:
        raise SeedDataError(f"{scene.name}: the camera found no object; check the scene file")
    return SeedObservation(
        name=obs.environment.name,
        category=scene.category,
        image_png=_png(obs.frame.rgb),
        object_ids=obs.environment.object_ids,
        masks=tuple(np.asarray(o.mask, dtype=bool) for o in obs.objects),
        environment=obs.environment,
        missed=tuple(obs.missed),
        seed_set=seed_set,
    )


def _keep_extracted(
    identifications: list[Identification], environments: dict[str, Environment]
) -> tuple[list[Identification], int, int]:
    """Identifications restricted to extracted objects; counts of dropped selections and answers."""
    kept, dropped_selections, dropped_answers = [], 0, 0
    for ident in identifications:
        present = set(environments[ident.environment].object_ids)
        selected = tuple(o for o in ident.selected if o in present)
        dropped_selections += len(ident.selected) - len(selected)
        if not selected:
            dropped_answers += 1
            continue
        kept.append(Identification(ident.environment, ident.description, selected,
                                   ident.annotator, ident.synthetic))
    return kept, dropped_selections, dropped_answers


def _set_scenes(seed_set: SeedSet) -> dict[str, Scene]:
    return {s.name or "": s for s in (load_scene(p) for p in seed_set.scene_paths())}


def _observe_all(scenes: list[tuple[str, Scene]], progress: bool) -> list[SeedObservation]:
    bar = tqdm(scenes, desc="observing seed scenes", unit="scene", file=sys.stderr,
               disable=not progress)
    return [observe_seed_scene(scene, set_name) for set_name, scene in bar]


def _set_report(
    observations: list[SeedObservation],
    descriptions: Mapping[str, Sequence[Description]],
    simulated: int,
    kept: int,
    dropped: tuple[int, int],
) -> dict[str, Any]:
    return {
        "environments": len(observations),
        "blocks_missed": sum(len(o.missed) for o in observations),
        "descriptions": sum(len(v) for v in descriptions.values()),
        "identifications_simulated": simulated,
        "identifications": kept,
        "missed_blocks": {o.name: list(o.missed) for o in observations if o.missed},
        "dropped_selections": dropped[0],
        "dropped_identifications": dropped[1],
    }


def _total_report(by_set: dict[str, dict[str, Any]]) -> dict[str, Any]:
    counts = ("environments", "blocks_missed", "descriptions", "identifications_simulated",
              "identifications", "dropped_selections", "dropped_identifications")
    total: dict[str, Any] = {k: sum(r[k] for r in by_set.values()) for k in counts}
    total["missed_blocks"] = {k: v for r in by_set.values() for k, v in r["missed_blocks"].items()}
    total["sets"] = by_set
    return total


def build_seed(progress: bool = True) -> SeedBuild:
    """Observe the 28 scenes, run each set's crowd and assemble the dataset (progress on stderr)."""
    sets = seed_sets()
    scenes = {s.name: _set_scenes(s) for s in sets}
    observations = _observe_all([(k, sc) for k, v in scenes.items() for sc in v.values()],
                                progress)
    environments = {o.name: o.environment for o in observations}
    kept_all: list[Identification] = []
    by_set: dict[str, dict[str, Any]] = {}
    for seed_set in sets:
        descriptions = seed_set.descriptions()
        answers = seed_set.crowd(scenes[seed_set.name], descriptions)
        kept, dropped_selections, dropped_answers = _keep_extracted(answers, environments)
        kept_all += kept
        own = [o for o in observations if o.seed_set == seed_set.name]
        by_set[seed_set.name] = _set_report(own, descriptions, len(answers), len(kept),
                                            (dropped_selections, dropped_answers))
    report = _total_report(by_set)
    if progress:
        print(_summary_line(report), file=sys.stderr)
    return SeedBuild(Dataset(environments, kept_all), observations, report)


def _summary_line(report: dict[str, Any]) -> str:
    parts = [
        f"{name} {r['identifications']} of {r['identifications_simulated']} identifications "
        f"({r['descriptions']} descriptions, {r['environments']} environments, "
        f"{r['blocks_missed']} blocks missed, {r['dropped_identifications']} emptied)"
        for name, r in report["sets"].items()
    ]
    return "seed data (synthetic): " + "; ".join(parts)


def build_seed_dataset(progress: bool = True) -> Dataset:
    """The seed :class:`Dataset` (6,600 + 520 synthetic identifications), built from scratch."""
    return build_seed(progress).dataset


def seed_subset(dataset: Dataset, seed_set: str) -> Dataset:
    """The part of a seed dataset in one set's environments: 'paper' (categories 1-5, the paper's
    6,600 plain identifications) or 'relational' (category 6)."""
    if seed_set not in SEED_SETS:
        raise ValueError(f"unknown seed set {seed_set!r}; use one of {', '.join(SEED_SETS)}")
    relational = {p.stem for p in relational_scene_paths()}
    names = [n for n in dataset.environments if (n in relational) == (seed_set == "relational")]
    return dataset.subset(names)


# ----------------------------------------------------------------------------- cache


def seed_dir(data_dir: Path | None = None) -> Path:
    """``<data_dir>/seed`` (data_dir from the settings when None)."""
    if data_dir is None:
        from backend.settings import get_settings

        data_dir = get_settings().data_dir
    return Path(data_dir) / "seed"


def _write_atomic(path: Path, content: bytes) -> None:
    """Write via a temporary file renamed into place (safe with concurrent builders)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(content)
    tmp.replace(path)


def _write_cache(build: SeedBuild, folder: Path, digest: str) -> None:
    """Write images and masks first and the dataset file last, so a complete file means a
    complete cache."""
    for obs in build.observations:
        _write_atomic(folder / "images" / f"{obs.name}.png", obs.image_png)
        for object_id, mask in zip(obs.object_ids, obs.masks, strict=True):
            mask_png = _png(mask.astype(np.uint8) * 255)
            _write_atomic(folder / "masks" / obs.name / f"{object_id}.png", mask_png)
    data = build.dataset.to_dict()
    data.update(
        seed_format=SEED_FORMAT,
        content_hash=digest,
        synthetic=True,
        report=build.report,
        observations=[
            {"name": o.name, "category": o.category, "object_ids": list(o.object_ids),
             "missed": list(o.missed), "seed_set": o.seed_set}
            for o in build.observations
        ],
    )
    _write_atomic(folder / "dataset.json", json.dumps(data).encode("utf-8"))


def _read_cache(folder: Path, digest: str) -> dict[str, Any] | None:
    try:
        data = json.loads((folder / "dataset.json").read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    if not isinstance(data, dict) or data.get("content_hash") != digest:
        return None
    return data


def _cached_or_built(data_dir: Path | None, progress: bool) -> tuple[dict[str, Any], Path]:
    folder = seed_dir(data_dir)
    digest = content_hash()
    data = _read_cache(folder, digest)
    if data is None:
        folder.mkdir(parents=True, exist_ok=True)
        _write_cache(build_seed(progress), folder, digest)
        data = _read_cache(folder, digest)
        if data is None:
            raise SeedDataError(f"could not write the seed cache in {folder}; is it writable?")
    return data, folder


def load_seed_dataset(data_dir: Path | None = None, progress: bool = True) -> Dataset:
    """The seed dataset from ``<data_dir>/seed/dataset.json``, built first if missing or stale."""
    data, _ = _cached_or_built(data_dir, progress)
    return Dataset.from_dict(data)


def seed_dataset_path(data_dir: Path | None = None, progress: bool = True) -> Path:
    """The path of the cached seed dataset file (built first if missing or stale)."""
    _, folder = _cached_or_built(data_dir, progress)
    return folder / "dataset.json"


def _read_mask(path: Path) -> np.ndarray:
    try:
        return np.asarray(Image.open(path)) > 127
    except (OSError, ValueError) as exc:
        raise SeedDataError(f"seed mask {path} cannot be read ({exc})") from None


def _read_observations(data: dict[str, Any], folder: Path) -> list[SeedObservation]:
    envs = {e["name"]: Environment.from_dict(e) for e in data["environments"]}
    out = []
    for record in data["observations"]:
        name = record["name"]
        ids = tuple(record["object_ids"])
        image = folder / "images" / f"{name}.png"
        if not image.exists():
            raise SeedDataError(f"seed image {image} is missing")
        masks = tuple(_read_mask(folder / "masks" / name / f"{i}.png") for i in ids)
        out.append(SeedObservation(name, record["category"], image.read_bytes(), ids, masks,
                                   envs[name], tuple(record["missed"]), record["seed_set"]))
    return out


def seed_observations(data_dir: Path | None = None, progress: bool = True) -> list[SeedObservation]:
    """Per seed environment (paper, then relational): camera image (PNG bytes), each object's
    mask and id (cached; a cache with a missing or unreadable image or mask is rebuilt)."""
    data, folder = _cached_or_built(data_dir, progress)
    try:
        return _read_observations(data, folder)
    except SeedDataError as exc:
        if progress:
            print(f"seed cache incomplete ({exc}); rebuilding", file=sys.stderr)
        _write_cache(build_seed(progress), folder, content_hash())
        data, folder = _cached_or_built(data_dir, progress)
        return _read_observations(data, folder)


def seed_descriptions() -> dict[str, list[Description]]:
    """The committed descriptions of both sets by environment (each with the block its writer
    meant): 660 plain ones of the paper environments, then 52 relational ones of r1-r6."""
    return {name: items for s in seed_sets() for name, items in s.descriptions().items()}


if __name__ == "__main__":
    _path = seed_dataset_path()
    _report = json.loads(_path.read_text(encoding="utf-8"))["report"]
    print(_path)
    print(json.dumps(_report))
