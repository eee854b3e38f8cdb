"""First-start seeding: environments (image, masks, features), descriptions, tasks and the
synthetic identifications, from a pluggable source of :class:`SeedBundle`.

Sources (``settings.seed_source``): ``sim`` (the 22 paper environments and the 6 relational
ones, rendered by ``sim.seed``),
``fixture`` (a small OpenCV-drawn set, for tests and quick starts), ``auto`` (sim if it is
installed, else fixture), ``none``.
"""

from __future__ import annotations

import hashlib
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.masks import encode_mask, mask_outline
from annotation_db.models import EnvironmentRow, Task
from annotation_db.queries import (
    NewSelection,
    add_selections,
    ensure_player,
    environment_count,
    get_or_create_description,
)
from annotation_db.session import transaction
from backend.identification.environment import RAW_2D_FEATURES, Environment
from backend.identification.features import raw_features_2d
from backend.identification.lexicon import load_lexicon
from backend.services.agreement import jaccard

Progress = Callable[[str], None]
#: A task is gold when this share of its synthetic annotators chose the same single object.
GOLD_AGREEMENT = 0.9


class SeedError(ValueError):
    """A seed bundle is inconsistent; the message names the environment or description."""


@dataclass(frozen=True)
class SeedEnvironment:
    """One environment to store: its image (PNG bytes), one mask per object, raw features."""

    id: str
    category: int | None
    image_png: bytes
    object_ids: tuple[str, ...]
    masks: tuple[np.ndarray, ...]
    features: np.ndarray
    feature_names: tuple[str, ...] = RAW_2D_FEATURES


@dataclass(frozen=True)
class SeedIdentification:
    """One synthetic annotator's answer to a description in an environment."""

    environment_id: str
    description: str
    annotator: str
    selected: tuple[str, ...]


@dataclass(frozen=True)
class SeedBundle:
    """Everything a fresh store is seeded with."""

    environments: tuple[SeedEnvironment, ...]
    descriptions: tuple[tuple[str, str], ...]  # (environment id, description text)
    identifications: tuple[SeedIdentification, ...] = ()
    #: Gold answers by (environment id, description); when empty, tasks whose synthetic
    #: annotators all chose the same single object become gold.
    gold: dict[tuple[str, str], tuple[str, ...]] = field(default_factory=dict)


# ----------------------------------------------------------------------------- sources


def _png_bytes(image_rgb: np.ndarray) -> bytes:
    ok, buffer = cv2.imencode(".png", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise SeedError("could not encode an environment image as PNG")
    return buffer.tobytes()


_FIXTURE_COLORS = {
    "red": (200, 30, 25),
    "green": (40, 150, 50),
    "blue": (30, 70, 190),
    "yellow": (240, 210, 30),
}
_FIXTURE_LAYOUTS = (
    (("red", 40, 90, 50), ("green", 140, 100, 50), ("blue", 240, 95, 50)),
    (("blue", 30, 60, 40), ("blue", 150, 140, 70), ("yellow", 250, 70, 40)),
    (("green", 50, 150, 60), ("red", 130, 40, 30), ("green", 210, 120, 45), ("red", 270, 60, 30)),
    (("yellow", 20, 40, 35), ("red", 110, 160, 45), ("blue", 200, 40, 35), ("green", 260, 170, 40)),
)


def _fixture_environment(
    index: int, layout: tuple[tuple[str, int, int, int], ...]
) -> tuple[SeedEnvironment, list[str]]:
    width, height = 320, 240
    image = np.full((height, width, 3), 150, dtype=np.uint8)
    masks, colors = [], []
    for color, x, y, side in layout:
        mask = np.zeros((height, width), dtype=np.uint8)
        cv2.rectangle(mask, (x, y), (x + side - 1, y + side - 1), 1, thickness=-1)
        image[mask.astype(bool)] = _FIXTURE_COLORS[color]
        masks.append(mask.astype(bool))
        colors.append(color)
    object_ids = tuple("abcdefgh"[: len(layout)])
    env = SeedEnvironment(
        id=f"fx{index + 1}",
        category=1 + index % 2,
        image_png=_png_bytes(image),
        object_ids=object_ids,
        masks=tuple(masks),
        features=raw_features_2d(image, masks),
    )
    return env, colors


def _fixture_predicates(env: SeedEnvironment, colors: list[str]) -> dict[str, np.ndarray]:
    x, y, area = env.features[:, 0], env.features[:, 1], env.features[:, 4]
    words = {c: np.array([k == c for k in colors]) for c in _FIXTURE_COLORS}
    words.update(
        left=x < x.mean(),
        right=x > x.mean(),
        top=y < y.mean(),
        bottom=y > y.mean(),
        small=area < area.mean(),
        big=area > area.mean(),
    )
    return words


def _fixture_answers(
    env: SeedEnvironment, colors: list[str], rng: np.random.Generator
) -> tuple[list[tuple[str, str]], list[SeedIdentification]]:
    words = _fixture_predicates(env, colors)
    present = [c for c in _FIXTURE_COLORS if words[c].any()]
    texts = [*present, "left", "right", "top", "bottom", "big", "small"]
    texts += [f"{c} {p}" for c in present for p in ("left", "right", "top", "bottom")]
    descriptions, answers = [], []
    for text in texts:
        fits = np.all([words[w] for w in text.split()], axis=0)
        if not fits.any():
            continue
        descriptions.append((env.id, text))
        for k in range(5):
            chosen = fits.copy()
            if chosen.sum() > 1 and rng.random() < 0.3:  # an annotator who picks only one
                chosen[:] = False
                chosen[rng.choice(np.flatnonzero(fits))] = True
            selected = tuple(o for o, c in zip(env.object_ids, chosen, strict=True) if c)
            answers.append(SeedIdentification(env.id, text, f"sim-{k + 1:02d}", selected))
    return descriptions, answers


def fixture_bundle(
    _data_dir: Path | None = None, n_environments: int = 4, seed: int = 0
) -> SeedBundle:
    """A small generated bundle: rectangles drawn with OpenCV, rule-based simulated annotators."""
    rng = np.random.default_rng(seed)
    envs, descriptions, answers = [], [], []
    for index in range(n_environments):
        env, colors = _fixture_environment(index, _FIXTURE_LAYOUTS[index % len(_FIXTURE_LAYOUTS)])
        d, a = _fixture_answers(env, colors, rng)
        envs.append(env)
        descriptions += d
        answers += a
    return SeedBundle(tuple(envs), tuple(descriptions), tuple(answers))


def sim_bundle(data_dir: Path | None = None) -> SeedBundle:
    """The 28 seed environments (paper and relational) with their descriptions and synthetic
    crowd, from ``sim.seed``."""
    from backend.services.sim_seed import load_sim_bundle

    return load_sim_bundle(data_dir)


def sim_available() -> bool:
    """Whether the simulator's seed data can be loaded."""
    import importlib.util

    return importlib.util.find_spec("sim.seed") is not None


SOURCES: dict[str, Callable[[Path | None], SeedBundle]] = {
    "fixture": fixture_bundle,
    "sim": sim_bundle,
}


def bundle_for(source: str, data_dir: Path | None = None) -> SeedBundle | None:
    """The bundle of the named source (None for 'none'); 'auto' prefers sim."""
    if source == "none":
        return None
    if source == "auto":
        source = "sim" if sim_available() else "fixture"
    if source not in SOURCES:
        raise SeedError(
            f"unknown seed source {source!r}; use one of auto, none, {', '.join(SOURCES)}"
        )
    return SOURCES[source](data_dir)


# ----------------------------------------------------------------------------- storing


def _normalised(text: str) -> str:
    return " ".join(load_lexicon().parse(text))


def _client_id(ident: SeedIdentification, occurrence: int) -> str:
    """A stable id: the same annotator may answer a description that repeats in an environment."""
    key = f"{ident.environment_id}\x1f{ident.description}\x1f{ident.annotator}\x1f{occurrence}"
    return "seed-" + hashlib.sha256(key.encode("utf-8")).hexdigest()[:40]


def _environment_row(env: SeedEnvironment) -> EnvironmentRow:
    Environment(env.id, env.object_ids, env.features, env.feature_names, env.category)  # validates
    if len(env.masks) != len(env.object_ids):
        raise SeedError(f"{env.id}: {len(env.masks)} masks for {len(env.object_ids)} objects")
    decoded = cv2.imdecode(np.frombuffer(env.image_png, np.uint8), cv2.IMREAD_COLOR)
    if decoded is None:
        raise SeedError(f"{env.id}: the image is not a decodable PNG")
    height, width = decoded.shape[:2]
    for oid, mask in zip(env.object_ids, env.masks, strict=True):
        if mask.shape != (height, width):
            raise SeedError(
                f"{env.id}: mask of {oid!r} is {mask.shape}, image is {(height, width)}"
            )
    return EnvironmentRow(
        id=env.id,
        category=env.category,
        image_png=env.image_png,
        image_width=width,
        image_height=height,
        object_ids=list(env.object_ids),
        masks=[encode_mask(m) for m in env.masks],
        outlines=[mask_outline(m) for m in env.masks],
        feature_names=list(env.feature_names),
        features=np.asarray(env.features, dtype=float).tolist(),
    )


def _gold_answers(bundle: SeedBundle) -> dict[tuple[str, str], tuple[str, ...]]:
    """Given gold answers, else: one object chosen alone by >= GOLD_AGREEMENT of the annotators."""
    if bundle.gold:
        return {(e, _normalised(t)): tuple(a) for (e, t), a in bundle.gold.items()}
    answers: dict[tuple[str, str], Counter[tuple[str, ...]]] = defaultdict(Counter)
    for ident in bundle.identifications:
        key = (ident.environment_id, _normalised(ident.description))
        answers[key][tuple(sorted(set(ident.selected)))] += 1
    gold: dict[tuple[str, str], tuple[str, ...]] = {}
    for key, counts in answers.items():
        answer, n = counts.most_common(1)[0]
        if len(answer) == 1 and n >= GOLD_AGREEMENT * sum(counts.values()):
            gold[key] = answer
    return gold


def _add_tasks(session: Session, bundle: SeedBundle, objects: dict[str, set[str]]) -> dict:
    gold = _gold_answers(bundle)
    tasks: dict[tuple[str, str], Task] = {}
    for env_id, raw_text in bundle.descriptions:
        if env_id not in objects:
            raise SeedError(f"description {raw_text!r} names unknown environment {env_id!r}")
        key = (env_id, _normalised(raw_text))
        if key in tasks:
            continue
        answer = gold.get(key)
        task = Task(
            environment_id=env_id,
            description_id=get_or_create_description(session, key[1]).id,
            is_gold=answer is not None,
            gold_answer=list(answer) if answer else None,
        )
        session.add(task)
        tasks[key] = task
    session.flush()
    return tasks


def _seed_selections(bundle: SeedBundle, tasks: dict, objects: dict) -> list[NewSelection]:
    rows = []
    occurrences: Counter[tuple[str, str, str]] = Counter()
    for ident in bundle.identifications:
        key = (ident.environment_id, _normalised(ident.description))
        occurrences[(*key, ident.annotator)] += 1
        task = tasks.get(key)
        if task is None:
            raise SeedError(f"identification for unknown task {key}")
        unknown = set(ident.selected) - objects[ident.environment_id]
        if unknown or not ident.selected:
            raise SeedError(f"identification {key} by {ident.annotator} selects {ident.selected}")
        agreement = (
            jaccard(frozenset(ident.selected), frozenset(task.gold_answer))
            if task.is_gold
            else None
        )
        rows.append(
            NewSelection(
                player_id=ident.annotator,
                task_id=task.id,
                outcome="selected",
                selected=tuple(ident.selected),
                client_id=_client_id(ident, occurrences[(*key, ident.annotator)]),
                synthetic=True,
                gold_agreement=agreement,
            )
        )
    return rows


def seed_store(
    factory: sessionmaker[Session], bundle: SeedBundle, progress: Progress = print
) -> bool:
    """Seed an empty store with ``bundle`` in one transaction; False if it already holds data."""
    with transaction(factory) as session:
        if environment_count(session) > 0:
            return False
        progress(f"seeding {len(bundle.environments)} environments")
        for env in bundle.environments:
            session.add(_environment_row(env))
        session.flush()
        objects = {e.id: set(e.object_ids) for e in bundle.environments}
        tasks = _add_tasks(session, bundle, objects)
        progress(f"seeding {len(tasks)} tasks and {len(bundle.identifications)} synthetic answers")
        for annotator in sorted({i.annotator for i in bundle.identifications}):
            ensure_player(session, annotator, f"synthetic {annotator}", synthetic=True)
        add_selections(session, _seed_selections(bundle, tasks, objects))
    return True
