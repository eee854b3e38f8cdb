"""Relational symbols on held-out scenes: does the relation do the work?

Leave-one-environment-out over the relational seed scenes (r1-r6, SYNTHETIC crowd): each fold's
model is fitted on every other seed environment (the 22 paper scenes included) and reads the
held-out scene's relational descriptions three ways. Top-1 is whether the model's most probable
object is among those the annotator selected:

* ``full``: the whole description (`red left_of blue`);
* ``referent``: its referent words alone (`red`; ties share the credit, no words = chance);
* ``chance``: a uniform pick.

The same folds with the environments stripped to their 2D features (an image sent without
depth) measure the 2D fallback of the relations. ``quick`` keeps two held-out scenes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from backend.identification.dataset import Dataset, Identification
from backend.identification.environment import RAW_2D_FEATURES, Environment
from backend.identification.lexicon import load_lexicon
from backend.identification.model import IdentificationModel

READINGS = ("full", "referent", "chance", "full_2d")


def _without_3d(env: Environment) -> Environment:
    """``env`` with its 2D raw features only, as an image without depth gives them."""
    keep = [env.feature_names.index(c) for c in RAW_2D_FEATURES]
    return Environment(env.name, env.object_ids, env.features[:, keep], RAW_2D_FEATURES)


def _top1(p: np.ndarray, selected: np.ndarray) -> float:
    """The share of the best objects (ties split) that the annotator selected."""
    best = np.isclose(p, p.max())
    return float(selected[best].sum() / best.sum())


def _readings(
    model: IdentificationModel, env: Environment, ident: Identification
) -> dict[str, float]:
    parsed = model.lexicon_.parse_description(ident.description)
    selected = np.isin(env.object_ids, ident.selected)
    words = list(ident.description)
    referent = (
        _top1(model.predict_proba(env, list(parsed.referent)), selected)
        if parsed.referent
        else float(selected.mean())
    )
    return {
        "full": _top1(model.predict_proba(env, words), selected),
        "referent": referent,
        "chance": float(selected.mean()),
        "full_2d": _top1(model.predict_proba(_without_3d(env), words), selected),
    }


def held_out_relational(dataset: Dataset, held_out: Sequence[str]) -> dict[str, Any]:
    """Mean top-1 of each reading over the relational identifications of ``held_out``."""
    relations = set(load_lexicon().relations)
    scores: dict[str, list[float]] = {r: [] for r in READINGS}
    per_env: dict[str, float] = {}
    for name in held_out:
        model = IdentificationModel().fit(dataset.subset([n for n in dataset.environments
                                                          if n != name]))
        env = dataset.environments[name]
        rows = [
            _readings(model, env, i)
            for i in dataset.identifications
            if i.environment == name and relations & set(i.description)
        ]
        for reading in READINGS:
            scores[reading] += [r[reading] for r in rows]
        per_env[name] = float(np.mean([r["full"] for r in rows]))
    return {
        "n": len(scores["full"]),
        **{r: float(np.mean(v)) for r, v in scores.items()},
        "per_environment": per_env,
    }


def run(quick: bool) -> dict[str, Any]:
    """Held-out relational top-1 on the seed data, printed."""
    from sim.seed import load_seed_dataset

    dataset = load_seed_dataset(progress=False)
    scenes = sorted(n for n, e in dataset.environments.items() if e.category == 6)
    figures = held_out_relational(dataset, scenes[:2] if quick else scenes)
    print(
        f"   held-out relational descriptions ({figures['n']} SYNTHETIC identifications, "
        f"{len(figures['per_environment'])} scenes left out in turn): top-1 "
        f"full {figures['full']:.1%}, referent words only {figures['referent']:.1%}, "
        f"chance {figures['chance']:.1%}; without 3D features (2D fallback) "
        f"{figures['full_2d']:.1%}"
    )
    per_env = ", ".join(f"{n} {v:.0%}" for n, v in figures["per_environment"].items())
    print(f"   full description per held-out scene: {per_env}")
    return figures
