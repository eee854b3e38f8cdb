"""Evaluation of generated descriptions: does a listener pick the target, and how long are they.

For every object of every environment, on held-out folds (the describing model is trained
without the object's environment, or category), each generator writes one description:

* ``exact``: the best of :func:`describe.describe` (exact search, ranking rule there);
* ``rsa``: the best of the RSA speaker S1 (:func:`pragmatics.rsa_describe`);
* ``incremental``: Dale & Reiter's Incremental Algorithm, preference order learned from the
  fold's training identifications.

Listeners:

* the **simulated listener**: the seed crowd's ten annotators (``sim.crowd.annotate``) read the
  description in the scene's ground truth and select every block they find plausible;
  ``accuracy`` counts a selection of k blocks containing the target as 1/k (the chance a pick
  among them is the target), ``exact`` counts only a selection of the target alone;
* the **data listener**: the held-out identifications (synthetic, on the seed data) whose
  description is the generated one, where any exists (``coverage`` says how often);
* the model itself (literal and pragmatic), trained without the environment.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from backend.identification.dataset import Dataset
from backend.identification.describe import (
    DEFAULT_MAX_SYMBOLS,
    DEFAULT_THRESHOLD,
    GeneratedDescription,
    describe,
    incremental_describe,
    learn_preference_order,
)
from backend.identification.evaluation import PROTOCOLS, _fold_assignment
from backend.identification.model import IdentificationModel
from backend.identification.pragmatics import (
    DEFAULT_ALPHA,
    DEFAULT_COST,
    cross_validate_listeners,
    pragmatic_proba,
    rsa_describe,
)

METHODS = ("exact", "rsa", "incremental")
LISTENER_SEED = 20


def _listener_rng(seed: int, key: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(key.encode())])


def _selection_scores(selections: Sequence[Sequence[str]], target: str) -> tuple[float, float]:
    """Mean 1/k credit for a k-block selection holding the target, and the share of exact hits."""
    credit = [(target in s) / len(s) for s in selections]
    exact = [tuple(s) == (target,) for s in selections]
    return float(np.mean(credit)), float(np.mean(exact))


def _simulated_listener(
    view: Any, crowd: Sequence[Any], symbols: tuple[str, ...], target: str, key: str, seed: int
) -> tuple[float, float]:
    from sim.crowd import annotate

    selections = [annotate(a, view, symbols, _listener_rng(seed, f"{key}/{a.id}")) for a in crowd]
    return _selection_scores(selections, target)


def _data_index(dataset: Dataset, model: IdentificationModel) -> dict[Any, list[tuple[str, ...]]]:
    """Selections per (environment, description as a set of symbols)."""
    index: dict[Any, list[tuple[str, ...]]] = {}
    for i in dataset.identifications:
        key = (i.environment, frozenset(model.lexicon_.parse(i.description)))
        index.setdefault(key, []).append(tuple(i.selected))
    return index


def _generate(
    model: IdentificationModel,
    env: Any,
    target: str,
    preference: tuple[str, ...],
    max_symbols: int,
    alpha: float,
    cost: float,
    threshold: float,
) -> dict[str, GeneratedDescription]:
    return {
        "exact": describe(model, env, target, max_symbols, top_k=1, threshold=threshold)[0],
        "rsa": rsa_describe(model, env, target, max_symbols, top_k=1, alpha=alpha, cost=cost)[0],
        "incremental": incremental_describe(model, env, target, preference),
    }


def generation_records(
    dataset: Dataset,
    scenes: Mapping[str, Any] | None = None,
    model: IdentificationModel | None = None,
    protocol: str = "environment",
    max_symbols: int = DEFAULT_MAX_SYMBOLS,
    alpha: float = DEFAULT_ALPHA,
    cost: float = DEFAULT_COST,
    seed: int = LISTENER_SEED,
    threshold: float = DEFAULT_THRESHOLD,
) -> list[dict[str, Any]]:
    """One record per (environment, target, method) with the description and every listener."""
    from sim.crowd import make_crowd, scene_view

    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}")
    template = model if model is not None else IdentificationModel()
    scenes = scenes or {}
    crowd = make_crowd()
    names = tuple(dataset.environments)
    folds = _fold_assignment(names, [dataset.environments[n].category for n in names], protocol)
    records: list[dict[str, Any]] = []
    for fold in np.unique(folds[folds >= 0]):
        test = [n for n, f in zip(names, folds, strict=True) if f == fold]
        train = dataset.subset([n for n in names if n not in test])
        if len(train) == 0:
            continue
        fitted = IdentificationModel(lexicon=template.lexicon, **template.get_params()).fit(train)
        preference = learn_preference_order(fitted, train)
        held_out = _data_index(dataset.subset(test), fitted)
        for env_name in test:
            env = dataset.environments[env_name]
            view = scene_view(scenes[env_name]) if env_name in scenes else None
            for target in env.object_ids:
                generated = _generate(
                    fitted, env, target, preference, max_symbols, alpha, cost, threshold
                )
                for method, g in generated.items():
                    records.append(
                        _record(fitted, env, target, method, g, view, crowd, held_out, seed)
                    )
    return records


def _record(
    model: IdentificationModel,
    env: Any,
    target: str,
    method: str,
    generated: GeneratedDescription,
    view: Any,
    crowd: Sequence[Any],
    held_out: dict[Any, list[tuple[str, ...]]],
    seed: int,
) -> dict[str, Any]:
    t = env.object_ids.index(target)
    record: dict[str, Any] = {
        "environment": env.name,
        "category": env.category,
        "target": target,
        "method": method,
        "description": generated.text,
        "length": len(generated.symbols),
        "literal_probability": generated.probability,
        "pragmatic_probability": float(pragmatic_proba(model, env, generated.symbols)[t]),
        "simulated_accuracy": None,
        "simulated_exact": None,
        "data_accuracy": None,
        "data_n": 0,
    }
    from sim.descriptions import SYMBOLS as CROWD_SYMBOLS  # the words the crowd reads

    if view is not None and set(generated.symbols) <= set(CROWD_SYMBOLS):
        key = f"{env.name}/{target}/{generated.text}"
        acc, exact = _simulated_listener(view, crowd, generated.symbols, target, key, seed)
        record["simulated_accuracy"], record["simulated_exact"] = acc, exact
    matches = held_out.get((env.name, frozenset(generated.symbols)), [])
    if matches:
        record["data_accuracy"], _ = _selection_scores(matches, target)
        record["data_n"] = len(matches)
    return record


def _mean(values: Sequence[float | None]) -> float | None:
    present = [v for v in values if v is not None]
    return float(np.mean(present)) if present else None


def summarise(records: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per method: targets, mean length, listener accuracies, data coverage."""
    out: dict[str, dict[str, Any]] = {}
    for method in METHODS:
        rows = [r for r in records if r["method"] == method]
        if not rows:
            continue
        covered = [r for r in rows if r["data_n"] > 0]
        out[method] = {
            "targets": len(rows),
            "mean_length": _mean([r["length"] for r in rows]),
            "simulated_accuracy": _mean([r["simulated_accuracy"] for r in rows]),
            "simulated_exact": _mean([r["simulated_exact"] for r in rows]),
            "literal_probability": _mean([r["literal_probability"] for r in rows]),
            "pragmatic_probability": _mean([r["pragmatic_probability"] for r in rows]),
            "data_coverage": len(covered) / len(rows),
            "data_accuracy": _mean([r["data_accuracy"] for r in covered]),
        }
    return out


def summarise_by_category(records: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """:func:`summarise` per environment category (environments without one are left out)."""
    categories = sorted({r["category"] for r in records if r["category"] is not None})
    return {str(c): summarise([r for r in records if r["category"] == c]) for c in categories}


def comparison(summary: Mapping[str, Mapping[str, Any]], method: str = "exact") -> dict[str, Any]:
    """``method`` against the Incremental Algorithm: length and simulated-listener differences."""
    ours, ia = summary.get(method), summary.get("incremental")
    if ours is None or ia is None:
        return {}
    shorter = ours["mean_length"] - ia["mean_length"]
    accuracy = (
        None
        if ours["simulated_accuracy"] is None or ia["simulated_accuracy"] is None
        else ours["simulated_accuracy"] - ia["simulated_accuracy"]
    )
    return {
        "method": method,
        "length_difference": shorter,
        "simulated_accuracy_difference": accuracy,
        "shorter_at_equal_or_better_accuracy": bool(
            shorter < 0 and accuracy is not None and accuracy >= 0
        ),
    }


def evaluate_descriptions(
    dataset: Dataset,
    scenes: Mapping[str, Any] | None = None,
    model: IdentificationModel | None = None,
    protocols: Sequence[str] = PROTOCOLS,
    max_symbols: int = DEFAULT_MAX_SYMBOLS,
    alpha: float = DEFAULT_ALPHA,
    cost: float = DEFAULT_COST,
) -> dict[str, Any]:
    """Generation (per protocol) and listeners (literal vs pragmatic, per protocol), JSON-ready."""
    generation = {}
    for protocol in protocols:
        records = generation_records(dataset, scenes, model, protocol, max_symbols, alpha, cost)
        summary = summarise(records)
        generation[protocol] = {
            "summary": summary,
            "by_category": summarise_by_category(records),
            "comparison": [comparison(summary, m) for m in ("exact", "rsa")],
            "records": records,
        }
    listeners = {p: cross_validate_listeners(dataset, p, model, alpha, cost) for p in protocols}
    synthetic = any(i.synthetic for i in dataset.identifications)
    return {
        "synthetic_identifications": synthetic,
        "max_symbols": max_symbols,
        "alpha": alpha,
        "cost": cost,
        "generation": generation,
        "listeners": listeners,
    }


def _pct(value: float | None) -> str:
    return f"{value * 100:5.1f}%" if value is not None else "    -"


def _category_lines(by_category: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """One line per category: each method's mean length and simulated accuracy."""
    lines = []
    for category, summary in by_category.items():
        cells = "  ".join(
            f"{m} {s['mean_length']:.2f} / {_pct(s['simulated_accuracy']).strip()}"
            for m, s in summary.items()
        )
        lines.append(f"  γ{category} (length / sim acc): {cells}")
    return lines


def format_describe_table(result: Mapping[str, Any]) -> str:
    """The generation and listener tables as text."""
    data_label = "data (synthetic)" if result["synthetic_identifications"] else "data (people)"
    lines = [
        f"Description generation (held-out folds; max {result['max_symbols']} symbols; "
        f"RSA alpha {result['alpha']}, cost {result['cost']})"
    ]
    for protocol, block in result["generation"].items():
        lines.append(f"\nleave-one-{protocol}-out")
        lines.append(
            f"{'method':<12} {'targets':>7} {'length':>6} {'sim acc':>7} {'sim exact':>9} "
            f"{'P_L0':>6} {'P_L1':>6}  {data_label + ' acc (coverage)'}"
        )
        for method, s in block["summary"].items():
            lines.append(
                f"{method:<12} {s['targets']:>7} {s['mean_length']:>6.2f} "
                f"{_pct(s['simulated_accuracy']):>7} {_pct(s['simulated_exact']):>9} "
                f"{_pct(s['literal_probability']):>6} {_pct(s['pragmatic_probability']):>6}  "
                f"{_pct(s['data_accuracy'])} ({s['data_coverage'] * 100:.0f}%)"
            )
        lines.extend(_category_lines(block["by_category"]))
        for c in block["comparison"]:
            if not c:
                continue
            acc = c["simulated_accuracy_difference"]
            verdict = "yes" if c["shorter_at_equal_or_better_accuracy"] else "no"
            lines.append(
                f"{c['method']} vs incremental: {c['length_difference']:+.2f} symbols, "
                f"simulated accuracy {'-' if acc is None else f'{acc * 100:+.1f} points'}; "
                f"shorter at equal or better accuracy: {verdict}"
            )
    lines.append("\nLiteral vs pragmatic listener (held-out identifications)")
    lines.append(f"{'protocol':<12} {'listener':<10} {'t_lklh':>7} {'KL':>6} {'top-1':>6}")
    for protocol, row in result["listeners"].items():
        for listener in ("literal", "pragmatic"):
            m = row[listener]
            lines.append(
                f"{protocol:<12} {listener:<10} {_pct(m['t_lklh']):>7} {m['kl']:>6.3f} "
                f"{_pct(m['top1']):>6}"
            )
    return "\n".join(lines)
