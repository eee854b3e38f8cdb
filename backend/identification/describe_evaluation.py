"""Evaluation of generated descriptions: does a listener pick the target, and how long are they.

For every object of every environment, on held-out folds (the describing model is trained
without the object's environment, or category), each generator writes one description:

* ``exact``: the best of :func:`describe.describe` (exact search, ranking rule there; relational
  descriptions too when the fold's model has relations);
* ``rsa``: the best of the RSA speaker S1 (:func:`pragmatics.rsa_describe`; plain and relational
  alternatives);
* ``incremental``: Dale & Reiter's Incremental Algorithm, preference order learned from the
  fold's training identifications. It stays plain: it is the paper-era baseline.

Listeners:

* the **simulated listener**: the seed crowd's ten annotators read the description in the
  scene's ground truth and select every block they find plausible (``sim.crowd.annotate``, or
  ``sim.crowd.annotate_relational`` for a description with a relation word);
  ``accuracy`` counts a selection of k blocks containing the target as 1/k (the chance a pick
  among them is the target), ``exact`` counts only a selection of the target alone;
* the **data listener**: the held-out identifications (synthetic, on the seed data) whose
  description is the generated one, where any exists (``coverage`` says how often);
* the model itself (literal and pragmatic), trained without the environment.

The comparison with the Incremental Algorithm is reported over all environments, over the paper
categories 1-5 and over the relational category 6 (:data:`CATEGORY_GROUPS`).
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from backend.identification.dataset import Dataset
from backend.identification.describe import (
    DEFAULT_MAX_SYMBOLS,
    DEFAULT_RELATION_COST,
    DEFAULT_THRESHOLD,
    GeneratedDescription,
    describe,
    incremental_describe,
    learn_preference_order,
)
from backend.identification.evaluation import PROTOCOLS, _fold_assignment
from backend.identification.lexicon import Lexicon, load_lexicon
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
#: The environment groups the comparison with the Incremental Algorithm is reported for.
CATEGORY_GROUPS: dict[str, tuple[int, ...] | None] = {
    "all": None,
    "paper (1-5)": (1, 2, 3, 4, 5),
    "relational (6)": (6,),
}


def _listener_rng(seed: int, key: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(key.encode())])


def _selection_scores(selections: Sequence[Sequence[str]], target: str) -> tuple[float, float]:
    """Mean 1/k credit for a k-block selection holding the target, and the share of exact hits."""
    credit = [(target in s) / len(s) for s in selections]
    exact = [tuple(s) == (target,) for s in selections]
    return float(np.mean(credit)), float(np.mean(exact))


def simulated_selections(
    scene: Any, view: Any, crowd: Sequence[Any], words: tuple[str, ...], key: str, seed: int
) -> list[tuple[str, ...]] | None:
    """Each simulated annotator's selection for ``words`` in ``scene`` (seeded by ``key``), or
    None when the crowd cannot read them (a word it does not know, more than one relation)."""
    from sim.crowd import annotate, annotate_relational
    from sim.descriptions import RELATIONS, SYMBOLS

    relations = [w for w in words if w in RELATIONS]
    if not set(words) - set(relations) <= set(SYMBOLS) or len(relations) > 1:
        return None
    if relations:
        return [
            annotate_relational(a, scene, words, _listener_rng(seed, f"{key}/{a.id}"), view)
            for a in crowd
        ]
    return [annotate(a, view, words, _listener_rng(seed, f"{key}/{a.id}")) for a in crowd]


def _data_index(dataset: Dataset, lexicon: Lexicon) -> dict[Any, list[tuple[str, ...]]]:
    """Selections per (environment, order-free description key: referent, relation, landmark)."""
    index: dict[Any, list[tuple[str, ...]]] = {}
    for i in dataset.identifications:
        key = (i.environment, lexicon.parse_description(i.description).key())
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
    relation_cost: float,
) -> dict[str, GeneratedDescription]:
    rsa = rsa_describe(model, env, target, max_symbols, 1, alpha, cost, relation_cost=relation_cost)
    return {
        "exact": describe(model, env, target, max_symbols, top_k=1, threshold=threshold)[0],
        "rsa": rsa[0],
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
    relation_cost: float = DEFAULT_RELATION_COST,
) -> list[dict[str, Any]]:
    """One record per (environment, target, method) with the description and every listener."""
    from sim.crowd import make_crowd, scene_view

    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}")
    template = model if model is not None else IdentificationModel()
    lexicon = template.lexicon if template.lexicon is not None else load_lexicon()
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
        held_out = _data_index(dataset.subset(test), lexicon)
        for env_name in test:
            env = dataset.environments[env_name]
            scene = scenes.get(env_name)
            listener = _Listener(scene, scene_view(scene) if scene else None, crowd, seed)
            for target in env.object_ids:
                generated = _generate(
                    fitted,
                    env,
                    target,
                    preference,
                    max_symbols,
                    alpha,
                    cost,
                    threshold,
                    relation_cost,
                )
                for method, g in generated.items():
                    l1 = pragmatic_proba(fitted, env, g.symbols, relation_cost=relation_cost)
                    records.append(_record(lexicon, env, target, method, g, l1, listener, held_out))
    return records


@dataclass(frozen=True)
class _Listener:
    """The simulated crowd in one scene (``scene`` None: no simulated listener)."""

    scene: Any
    view: Any
    crowd: Sequence[Any]
    seed: int


def _record(
    lexicon: Lexicon,
    env: Any,
    target: str,
    method: str,
    generated: GeneratedDescription,
    pragmatic: np.ndarray,
    listener: _Listener,
    held_out: dict[Any, list[tuple[str, ...]]],
) -> dict[str, Any]:
    t = env.object_ids.index(target)
    parsed = lexicon.parse_description(generated.symbols)
    record: dict[str, Any] = {
        "environment": env.name,
        "category": env.category,
        "target": target,
        "method": method,
        "description": generated.text,
        "length": len(generated.symbols),
        "relational": parsed.is_relational,
        "literal_probability": generated.probability,
        "pragmatic_probability": float(pragmatic[t]),
        "simulated_accuracy": None,
        "simulated_exact": None,
        "data_accuracy": None,
        "data_n": 0,
    }
    if listener.scene is not None:
        key = f"{env.name}/{target}/{generated.text}"
        selections = simulated_selections(
            listener.scene, listener.view, listener.crowd, generated.symbols, key, listener.seed
        )
        if selections is not None:
            acc, exact = _selection_scores(selections, target)
            record["simulated_accuracy"], record["simulated_exact"] = acc, exact
    matches = held_out.get((env.name, parsed.key()), [])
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
            "relational_share": _mean([float(r["relational"]) for r in rows]),
        }
    return out


def summarise_by_category(records: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """:func:`summarise` per environment category (environments without one are left out)."""
    categories = sorted({r["category"] for r in records if r["category"] is not None})
    return {str(c): summarise([r for r in records if r["category"] == c]) for c in categories}


def comparisons_by_group(records: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """The exact generator and RSA against the Incremental Algorithm, per
    :data:`CATEGORY_GROUPS` group that has records."""
    out = {}
    for group, categories in CATEGORY_GROUPS.items():
        rows = [r for r in records if categories is None or r["category"] in categories]
        if rows:
            summary = summarise(rows)
            out[group] = [comparison(summary, m) for m in ("exact", "rsa")]
    return out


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
    relation_cost: float = DEFAULT_RELATION_COST,
) -> dict[str, Any]:
    """Generation (per protocol) and listeners (literal vs pragmatic, per protocol), JSON-ready."""
    generation = {}
    for protocol in protocols:
        records = generation_records(
            dataset,
            scenes,
            model,
            protocol,
            max_symbols,
            alpha,
            cost,
            relation_cost=relation_cost,
        )
        summary = summarise(records)
        generation[protocol] = {
            "summary": summary,
            "by_category": summarise_by_category(records),
            "comparison": [comparison(summary, m) for m in ("exact", "rsa")],
            "comparison_by_group": comparisons_by_group(records),
            "records": records,
        }
    listeners = {
        p: cross_validate_listeners(dataset, p, model, alpha, cost, relation_cost)
        for p in protocols
    }
    synthetic = any(i.synthetic for i in dataset.identifications)
    return {
        "synthetic_identifications": synthetic,
        "max_symbols": max_symbols,
        "alpha": alpha,
        "cost": cost,
        "relation_cost": relation_cost,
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
        f"RSA alpha {result['alpha']}, cost {result['cost']}, "
        f"relation cost {result.get('relation_cost', 0.0)})"
    ]
    for protocol, block in result["generation"].items():
        lines.append(f"\nleave-one-{protocol}-out")
        lines.append(
            f"{'method':<12} {'targets':>7} {'length':>6} {'sim acc':>7} {'sim exact':>9} "
            f"{'P_L0':>6} {'P_L1':>6} {'relational':>10}  {data_label + ' acc (coverage)'}"
        )
        for method, s in block["summary"].items():
            lines.append(
                f"{method:<12} {s['targets']:>7} {s['mean_length']:>6.2f} "
                f"{_pct(s['simulated_accuracy']):>7} {_pct(s['simulated_exact']):>9} "
                f"{_pct(s['literal_probability']):>6} {_pct(s['pragmatic_probability']):>6} "
                f"{_pct(s['relational_share']):>10}  "
                f"{_pct(s['data_accuracy'])} ({s['data_coverage'] * 100:.0f}%)"
            )
        lines.extend(_category_lines(block["by_category"]))
        groups = block.get("comparison_by_group") or {"all": block["comparison"]}
        for group, comparisons in groups.items():
            lines.extend(_comparison_line(group, c) for c in comparisons if c)
    lines.append("\nLiteral vs pragmatic listener (held-out identifications)")
    lines.append(
        f"{'protocol':<12} {'environments':<14} {'listener':<10} {'t_lklh':>7} {'KL':>6} "
        f"{'top-1':>6}"
    )
    for protocol, row in result["listeners"].items():
        rows = {"all": row, **{f"γ{c}": m for c, m in row.get("by_category", {}).items()}}
        for label, metrics in rows.items():
            for listener in ("literal", "pragmatic"):
                m = metrics[listener]
                lines.append(
                    f"{protocol:<12} {label:<14} {listener:<10} {_pct(m['t_lklh']):>7} "
                    f"{m['kl']:>6.3f} {_pct(m['top1']):>6}"
                )
    return "\n".join(lines)


def _comparison_line(group: str, c: Mapping[str, Any]) -> str:
    acc = c["simulated_accuracy_difference"]
    verdict = "yes" if c["shorter_at_equal_or_better_accuracy"] else "no"
    return (
        f"{group}: {c['method']} vs incremental: {c['length_difference']:+.2f} symbols, "
        f"simulated accuracy {'-' if acc is None else f'{acc * 100:+.1f} points'}; "
        f"shorter at equal or better accuracy: {verdict}"
    )
