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

import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from backend.identification.dataset import Identification
from sim.descriptions import (
    COLOUR_SYMBOLS,
    SYMBOLS,
    Description,
    Interpretation,
    block_colour_name,
    colour_degrees,
    degrees_from_ranks,
    load_descriptions,
    ranks_from_measures,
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
    words = _read_symbols(annotator, symbols, rng)
    context = _context(view, words, annotator)
    ranks = ranks_from_measures(view.measures, context, annotator.reading.image_reliance)
    jitter = rng.normal(0.0, annotator.perception_noise, (len(ranks), len(view.block_ids)))
    noisy = {k: np.clip(v + e, 0.0, 1.0) for (k, v), e in zip(ranks.items(), jitter, strict=True)}
    degrees = degrees_from_ranks(noisy, view.colours, annotator.reading)
    scores = np.prod(degrees[[SYMBOLS.index(s) for s in words]], axis=0)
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


if __name__ == "__main__":
    _descriptions = load_descriptions()
    _answers = crowd_identifications(descriptions=_descriptions)
    print(f"{len(_answers)} synthetic identifications by {N_ANNOTATORS} simulated annotators")
    print("category  modal agreement  intended selected  mean selected  single block  ceiling")
    for _c, _s in agreement_summary(_answers, _descriptions).items():
        print(f"{_c:>8}  {_s['modal_agreement']:>15.0%}  {_s['intended_selected']:>17.0%}  "
              f"{_s['mean_selected']:>13.2f}  {_s['single_block']:>12.0%}  {_s['ceiling']:>7.1%}")
