"""A simulated crowd of annotators: synthetic identifications that bootstrap the model.

Ten annotators (``sim-01`` ... ``sim-10``) read each of the 660 descriptions of the paper
environments, as the paper's ten people did (section IV-B-2), and each selects every block it
finds plausible. They look at the scene itself (its ground truth: they are the "people"), each
with its own reading of the words (:class:`Annotator`):

- thresholds: how far from the leftmost block still counts as ``left`` (and likewise for the
  other positional words), and for ``tall``, ``thin``, ``big`` ... (``sim.descriptions``);
- colour tolerance: whether wood is ``yellow`` or ``white``, yellow ``white`` and so on;
- strictness with geometry words (an exponent on their degrees);
- how much height, size and slenderness are judged by the look in the camera view rather than
  in reality (a bar pointing away from the camera looks tall and thin);
- graded words are read among the blocks the colour words leave (``blue left``: the leftmost
  blue block);
- perception noise: every look at a scene jitters its sense of positions and sizes;
- how generous a selection is: a block is selected if it fits at least ``selection_ratio`` of
  the best fit; some annotators sometimes click only the single best block;
- attention slips (a word overlooked), left/right confusions and the occasional wrong click.

An annotator that finds nothing plausible still picks its best guess, so no identification is
empty. Everything is seeded: the same seed gives identical answers; each answer draws from a
generator keyed by (seed, description id, annotator), so answers do not depend on order. The
answers are :class:`~backend.identification.dataset.Identification` records marked
``synthetic=True``.
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from backend.identification.dataset import Dataset, Identification
from backend.identification.environment import Environment
from sim.descriptions import (
    COLOUR_SYMBOLS,
    RELATIONS,
    SYMBOLS,
    Description,
    Interpretation,
    block_colour_name,
    colour_degrees,
    degrees_from_ranks,
    load_descriptions,
    load_relational_descriptions,
    ranks_from_measures,
    relation_degrees,
    relational_scene_paths,
    relational_scores,
    scene_measures,
)
from sim.scene import Scene, load_scene, paper_scene_paths

CROWD_SEED = 10
N_ANNOTATORS = 10
ANNOTATOR_PREFIX = "sim-"
_SWAPS = {"left": "right", "right": "left"}


@dataclass(frozen=True)
class Annotator:
    """One simulated person: its reading of the words and its habits."""

    id: str
    reading: Interpretation
    perception_noise: float  # std of the jitter on the 0..1 within-scene ranks, per look
    selection_ratio: float  # selects every block scoring at least this share of the best
    single_pick_rate: float  # chance of clicking only the best block despite several fitting
    slip_rate: float  # chance of overlooking each word (never all of them)
    left_right_confusion: float  # chance of reading left as right or right as left
    mistake_rate: float  # chance of a wrong click: a random block instead of its answer


def make_crowd(n: int = N_ANNOTATORS, seed: int = CROWD_SEED) -> list[Annotator]:
    """``n`` annotators with seeded, different readings and habits."""
    if n < 1:
        raise ValueError(f"a crowd needs at least one annotator, got n={n}")
    rng = np.random.default_rng([seed, 0])
    return [_random_annotator(f"{ANNOTATOR_PREFIX}{i + 1:02d}", rng) for i in range(n)]


def _random_annotator(annotator_id: str, rng: np.random.Generator) -> Annotator:
    u = rng.uniform
    reading = Interpretation(
        position_threshold=u(0.2, 0.5),
        geometry_threshold=u(0.2, 0.45),
        softness=u(0.05, 0.12),
        geometry_strictness=u(0.6, 1.6),
        colour_tolerance=u(0.0, 1.0),
        image_reliance=u(0.0, 0.6),
    )
    return Annotator(
        id=annotator_id,
        reading=reading,
        perception_noise=u(0.01, 0.06),
        selection_ratio=u(0.3, 0.8),
        single_pick_rate=u(0.0, 0.25),
        slip_rate=u(0.01, 0.08),
        left_right_confusion=u(0.0, 0.02),
        mistake_rate=u(0.005, 0.03),
    )


def _read_symbols(
    annotator: Annotator, symbols: Sequence[str], rng: np.random.Generator
) -> list[str]:
    """The words as the annotator takes them in: confusions swapped, slips dropped."""
    read = [
        _SWAPS[s] if s in _SWAPS and rng.random() < annotator.left_right_confusion else s
        for s in symbols
    ]
    kept = [s for s in read if rng.random() >= annotator.slip_rate]
    return kept or [read[int(rng.integers(len(read)))]]


@dataclass(frozen=True)
class SceneView:
    """What an annotator looks at: the blocks' ground-truth measures and colours (computed once)."""

    block_ids: tuple[str, ...]
    measures: dict[str, np.ndarray]
    colours: list[str]


def scene_view(scene: Scene) -> SceneView:
    """The :class:`SceneView` of a scene."""
    colours = [block_colour_name(b) for b in scene.blocks]
    return SceneView(scene.block_ids, scene_measures(scene), colours)


def _context(view: SceneView, words: list[str], annotator: Annotator) -> np.ndarray:
    """The blocks the colour words leave; graded words (``left``, ``tall``) are read among them,
    so ``red right`` is the rightmost red block even when it stands in the middle."""
    colour_words = [w for w in words if w in COLOUR_SYMBOLS]
    if not colour_words:
        return np.ones(len(view.block_ids), dtype=bool)
    degrees = colour_degrees(view.colours, annotator.reading.colour_tolerance)
    fit = np.prod(degrees[[COLOUR_SYMBOLS.index(w) for w in colour_words]], axis=0)
    return fit >= annotator.selection_ratio * fit.max()


def annotate(
    annotator: Annotator, scene: Scene | SceneView, symbols: Sequence[str], rng: np.random.Generator
) -> tuple[str, ...]:
    """The block ids one annotator selects for a description of ``scene`` (never empty)."""
    unknown = [s for s in symbols if s not in SYMBOLS]
    if unknown:
        raise ValueError(
            f"the simulated crowd does not know symbol(s) {unknown}; it reads {', '.join(SYMBOLS)}"
        )
    view = scene if isinstance(scene, SceneView) else scene_view(scene)
    return _select(annotator, view, _word_scores(annotator, view, symbols, rng), rng)


def _word_scores(
    annotator: Annotator, view: SceneView, symbols: Sequence[str], rng: np.random.Generator
) -> np.ndarray:
    """How well each block fits the words as this annotator reads them in this look."""
    words = _read_symbols(annotator, symbols, rng)
    context = _context(view, words, annotator)
    ranks = ranks_from_measures(view.measures, context, annotator.reading.image_reliance)
    jitter = rng.normal(0.0, annotator.perception_noise, (len(ranks), len(view.block_ids)))
    noisy = {k: np.clip(v + e, 0.0, 1.0) for (k, v), e in zip(ranks.items(), jitter, strict=True)}
    degrees = degrees_from_ranks(noisy, view.colours, annotator.reading)
    return np.prod(degrees[[SYMBOLS.index(s) for s in words]], axis=0)


def _select(
    annotator: Annotator, view: SceneView, scores: np.ndarray, rng: np.random.Generator
) -> tuple[str, ...]:
    """The blocks this annotator clicks for ``scores`` (never none)."""
    chosen = np.nonzero(scores >= annotator.selection_ratio * scores.max())[0]
    if chosen.size > 1 and rng.random() < annotator.single_pick_rate:
        chosen = np.array([int(np.argmax(scores))])
    if rng.random() < annotator.mistake_rate:
        chosen = np.array([int(rng.integers(len(view.block_ids)))])
    return tuple(view.block_ids[int(i)] for i in chosen)


def _answer_rng(seed: int, description_id: str, annotator_id: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(f"{description_id}/{annotator_id}".encode())])


def crowd_identifications(
    scenes: Mapping[str, Scene] | None = None,
    descriptions: Mapping[str, Sequence[Description]] | None = None,
    seed: int = CROWD_SEED,
    n_annotators: int = N_ANNOTATORS,
) -> list[Identification]:
    """Every annotator's answer to every description (synthetic), in description order.

    Defaults: the 22 paper scenes and the committed descriptions (660 x 10 = 6,600 answers).
    """
    scenes = paper_scenes() if scenes is None else scenes
    descriptions = load_descriptions() if descriptions is None else descriptions
    crowd = make_crowd(n_annotators, seed)
    out = []
    for name, items in descriptions.items():
        if name not in scenes:
            raise ValueError(f"descriptions name environment {name!r}, which is not a scene given")
        view = scene_view(scenes[name])
        for d in items:
            for annotator in crowd:
                rng = _answer_rng(seed, d.id, annotator.id)
                selected = annotate(annotator, view, d.symbols, rng)
                out.append(Identification(name, d.symbols, selected, annotator.id, synthetic=True))
    return out


def paper_scenes() -> dict[str, Scene]:
    """The 22 paper scenes by name."""
    scenes = (load_scene(p) for p in paper_scene_paths())
    return {s.name or "": s for s in scenes}


def agreement_summary(
    answers: Sequence[Identification], descriptions: Mapping[str, Sequence[Description]]
) -> dict[int, dict[str, float]]:
    """Per category: how alike the crowd answers (share agreeing with the most common selection),
    how often the intended block is selected, mean selection size, share of single-block picks,
    and the ceiling of t_lklh for any model (the share choosing the most chosen block)."""
    intended = {(n, d.symbols): d.intended for n, ds in descriptions.items() for d in ds}
    groups: dict[tuple[str, tuple[str, ...]], list[tuple[str, ...]]] = {}
    for a in answers:
        groups.setdefault((a.environment, a.description), []).append(a.selected)
    rows: dict[int, list[tuple[float, ...]]] = {}
    for (env, symbols), selections in groups.items():
        sets = [frozenset(s) for s in selections]
        modal = max(sets.count(s) for s in sets) / len(sets)
        hit = float(np.mean([intended[(env, symbols)] in s for s in sets]))
        size = float(np.mean([len(s) for s in sets]))
        single = float(np.mean([len(s) == 1 for s in sets]))
        ceiling = max(float(np.mean([o in s for s in sets])) for o in frozenset().union(*sets))
        rows.setdefault(int(env[1]) if env[1].isdigit() else 0, []).append(
            (modal, hit, size, single, ceiling)
        )
    keys = ("modal_agreement", "intended_selected", "mean_selected", "single_block", "ceiling")
    return {
        c: dict(zip(keys, np.mean(np.array(v), axis=0).round(3).tolist(), strict=True))
        for c, v in sorted(rows.items())
    }


# ----------------------------------------------------------------------------- relations

#: Metres of position jitter per unit of an annotator's rank noise (0.25-1.5 cm per look).
RELATION_POSITION_NOISE = 0.25


def annotate_relational(
    annotator: Annotator,
    scene: Scene,
    words: Sequence[str],
    rng: np.random.Generator,
    view: SceneView | None = None,
) -> tuple[str, ...]:
    """The block ids one annotator selects for ``referent relation landmark`` (never empty).

    The annotator reads the landmark and referent words as in :func:`annotate` (its own
    thresholds, noise and slips), judges the relation on the table with its positions jittered,
    and weighs each block by the relation to the plausible landmarks (:func:`relational_scores`).
    """
    at = [i for i, w in enumerate(words) if w in RELATIONS]
    if len(at) != 1 or at[0] == len(words) - 1:
        raise ValueError(f"{' '.join(words)!r}: give referent words, one relation, landmark words")
    referent, relation, landmark = tuple(words[: at[0]]), words[at[0]], tuple(words[at[0] + 1 :])
    unknown = [s for s in (*referent, *landmark) if s not in SYMBOLS]
    if unknown:
        raise ValueError(f"the simulated crowd does not know symbol(s) {unknown}")
    view = view if view is not None else scene_view(scene)
    sigma = annotator.perception_noise * RELATION_POSITION_NOISE
    noise = rng.normal(0.0, sigma, (len(scene.blocks), 2))
    degrees = relation_degrees(scene, relation, noise)

    def word_scores(symbols: tuple[str, ...]) -> np.ndarray:
        return _word_scores(annotator, view, symbols, rng)

    scores = relational_scores(word_scores, degrees, referent, landmark)
    return _select(annotator, view, scores, rng)


def relational_scenes() -> dict[str, Scene]:
    """The relational scenes (``sim/scenes/relational``) by name."""
    scenes = (load_scene(p) for p in relational_scene_paths())
    return {s.name or "": s for s in scenes}


def relational_crowd_identifications(
    scenes: Mapping[str, Scene] | None = None,
    descriptions: Mapping[str, Sequence[Description]] | None = None,
    seed: int = CROWD_SEED,
    n_annotators: int = N_ANNOTATORS,
) -> list[Identification]:
    """Every annotator's answer to every relational description (synthetic)."""
    scenes = relational_scenes() if scenes is None else scenes
    descriptions = load_relational_descriptions() if descriptions is None else descriptions
    crowd = make_crowd(n_annotators, seed)
    out = []
    for name, items in descriptions.items():
        scene = scenes[name]
        view = scene_view(scene)
        for d in items:
            for annotator in crowd:
                rng = _answer_rng(seed, d.id, annotator.id)
                selected = annotate_relational(annotator, scene, d.symbols, rng, view)
                out.append(Identification(name, d.symbols, selected, annotator.id, synthetic=True))
    return out


def relational_environment(scene: Scene) -> Environment:
    """The environment of a relational scene as the robot sees it, like the paper scenes.

    :func:`sim.observe.observe_scene` renders the head camera, extracts the objects from RGB-D
    (a block standing on another is split from its support at the ledge) and names them after
    their blocks by mask overlap with the segmentation; no feature comes from the ground truth.
    Objects are in the extraction's left-to-right order; a block the extraction misses is absent.
    """
    from sim.observe import observe_scene  # pybullet is imported only when observing

    observation = observe_scene(scene)
    if observation.environment is None:
        raise ValueError(f"{scene.name}: the head camera found no object; check the scene file")
    return observation.environment


def relational_dataset(seed: int = CROWD_SEED) -> Dataset:
    """The relational scenes' environments and the crowd's answers to their descriptions."""
    scenes = relational_scenes()
    environments = {n: relational_environment(s) for n, s in scenes.items()}
    answers = []
    for ident in relational_crowd_identifications(scenes, seed=seed):
        present = set(environments[ident.environment].object_ids)
        selected = tuple(o for o in ident.selected if o in present)
        if selected:
            answers.append(dataclasses.replace(ident, selected=selected))
    return Dataset(environments, answers)


def plain_and_relational_dataset(data_dir: Path | None = None) -> Dataset:
    """The seed dataset's 22 paper environments (plain descriptions) plus the relational ones."""
    from sim.seed import load_seed_dataset, seed_subset

    plain = seed_subset(load_seed_dataset(data_dir, progress=False), "paper")
    relational = relational_dataset()
    return Dataset(
        {**plain.environments, **relational.environments},
        [*plain.identifications, *relational.identifications],
    )


def _print_agreement() -> None:
    descriptions = load_descriptions()
    answers = crowd_identifications(descriptions=descriptions)
    print(f"{len(answers)} synthetic identifications by {N_ANNOTATORS} simulated annotators")
    print("category  modal agreement  intended selected  mean selected  single block  ceiling")
    for c, row in agreement_summary(answers, descriptions).items():
        print(f"{c:>8}  {row['modal_agreement']:>15.0%}  {row['intended_selected']:>17.0%}  "
              f"{row['mean_selected']:>13.2f}  {row['single_block']:>12.0%}  "
              f"{row['ceiling']:>7.1%}")


if __name__ == "__main__":
    import sys

    if len(sys.argv) == 1:
        _print_agreement()
    elif len(sys.argv) == 2:
        plain_and_relational_dataset().save(sys.argv[1])
        print(f"wrote {sys.argv[1]} (seed + relational identifications)")
    else:
        sys.exit("usage: python -m sim.crowd [OUT.json]  (writes the seed + relational dataset)")
