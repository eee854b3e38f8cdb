"""Description generation: latency of the exact search, RSA, the pragmatic listener and the
Incremental Algorithm, for a plain model and for one with relations; and (full run) the
generators and listeners on the seed data.

Latency: environments of 5-40 objects (SYNTHETIC features, model fitted on SYNTHETIC simulated
annotators), a fresh Environment per call (features not cached) and a cached one. With
relations (model fitted on ``random_relational_dataset``): 6 and 20 objects, best / median /
maximum over many fresh random environments. The full run then evaluates on the seed dataset
(22 paper and 6 relational scenes, SYNTHETIC crowd): the exact generator at several
singling-out thresholds, RSA at several (alpha, cost, relation cost), both against the
Incremental Algorithm, with the simulated crowd as listener (leave-one-environment-out; all,
categories 1-5, category 6); and the pragmatic listener's held-out t_lklh / KL / top-1 at
several alpha against the literal one.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from backend.identification.describe import describe, incremental_describe, relational_describe
from backend.identification.environment import Environment
from backend.identification.model import IdentificationModel
from backend.identification.pragmatics import pragmatic_proba, rsa_describe
from backend.identification.synthetic import (
    random_dataset,
    random_environment,
    random_relational_dataset,
)


def _best_ms(function: Callable[[int], Any], repeats: int) -> tuple[float, float]:
    """Best and median milliseconds of ``function(k)`` over ``repeats`` calls."""
    times = []
    for k in range(repeats):
        start = time.perf_counter()
        function(k)
        times.append((time.perf_counter() - start) * 1e3)
    return min(times), statistics.median(times)


def _latency_row(
    model: IdentificationModel, base: Environment, preference: tuple[str, ...], repeats: int
) -> dict[str, tuple[float, float]]:
    """Best and median ms of each generator on ``base`` (fresh copies: features not cached)."""

    def fresh(k: int) -> Environment:
        return Environment(f"f{k}", base.object_ids, base.features.copy(), base.feature_names)

    target = base.object_ids[0]
    return {
        "describe_new_env": _best_ms(lambda k: describe(model, fresh(k), target), repeats),
        "describe_cached": _best_ms(lambda k: describe(model, base, target), repeats),
        "rsa_new_env": _best_ms(lambda k: rsa_describe(model, fresh(k), target), repeats),
        "pragmatic_proba": _best_ms(
            lambda k: pragmatic_proba(model, fresh(k), "red left"), repeats
        ),
        "incremental": _best_ms(
            lambda k: incremental_describe(model, fresh(k), target, preference), repeats
        ),
    }


def _latency(repeats: int) -> dict[str, Any]:
    dataset = random_dataset(np.random.default_rng(0), 20, 20, 5)
    model = IdentificationModel(l2=1e-3).fit(dataset)
    preference = tuple(model.lexicon_.symbols)
    out: dict[str, Any] = {}
    for n in (5, 10, 20, 40):
        base = random_environment(np.random.default_rng(n), n, f"gen{n}")
        row = _latency_row(model, base, preference, repeats)
        out[str(n)] = row
        cells = ", ".join(f"{k} {b:.2f} ms (median {m:.2f})" for k, (b, m) in row.items())
        print(f"   {n:>2} objects: {cells}")
    return out


def _spread_ms(function: Callable[[int], Any], repeats: int) -> dict[str, float]:
    """Best, median and maximum milliseconds of ``function(k)`` over ``repeats`` calls."""
    times = []
    for k in range(repeats):
        start = time.perf_counter()
        function(k)
        times.append((time.perf_counter() - start) * 1e3)
    return {"best": min(times), "median": statistics.median(times), "max": max(times)}


def _relational_row(
    model: IdentificationModel, envs: list[Environment], repeats: int
) -> dict[str, dict[str, float]]:
    """Best / median / max ms of each generator and listener, one environment per call."""

    def target(k: int) -> str:
        return envs[k].object_ids[k % envs[k].n_objects]

    calls: dict[str, Callable[[int], Any]] = {
        "describe": lambda k: describe(model, envs[k], target(k)),
        "relational_describe": lambda k: relational_describe(model, envs[k], target(k)),
        "rsa": lambda k: rsa_describe(model, envs[k], target(k)),
        "describe_pragmatic": lambda k: describe(model, envs[k], target(k), listener="pragmatic"),
        "pragmatic_proba_relational": lambda k: pragmatic_proba(model, envs[k], "red left_of blue"),
        "pragmatic_proba_plain": lambda k: pragmatic_proba(model, envs[k], "red left"),
    }
    return {name: _spread_ms(call, repeats) for name, call in calls.items()}


def _relational_latency(repeats: int) -> dict[str, Any]:
    """The generators and listeners with a model that has the six relations, on ``repeats``
    different random environments (features computed in the call)."""
    model = IdentificationModel().fit(random_relational_dataset(np.random.default_rng(3), 30))
    out: dict[str, Any] = {}
    for n in (6, 20):
        rng = np.random.default_rng(1000 + n)
        envs = [random_environment(rng, n, f"r{k}") for k in range(repeats)]
        row = _relational_row(model, envs, repeats)
        out[str(n)] = row
        cells = ", ".join(
            f"{k} {v['median']:.2f} ms (best {v['best']:.2f}, max {v['max']:.2f})"
            for k, v in row.items()
        )
        print(f"   {n:>2} objects, with relations: {cells}")
    return out


def _group_cells(records: list[dict[str, Any]], method: str) -> str:
    from backend.identification.describe_evaluation import CATEGORY_GROUPS, summarise

    cells = []
    for group, categories in CATEGORY_GROUPS.items():
        rows = [r for r in records if categories is None or r["category"] in categories]
        s = summarise(rows).get(method)
        if s:
            cells.append(
                f"{group} len {s['mean_length']:.2f} acc {s['simulated_accuracy'] * 100:.1f}% "
                f"exact {s['simulated_exact'] * 100:.1f}% relational "
                f"{s['relational_share'] * 100:.0f}%"
            )
    return "; ".join(cells)


def _seed_sweeps() -> dict[str, Any]:
    from backend.identification.describe_evaluation import generation_records, summarise
    from backend.identification.pragmatics import cross_validate_listeners
    from sim.crowd import paper_scenes, relational_scenes
    from sim.seed import load_seed_dataset

    dataset = load_seed_dataset(progress=False)
    scenes = {**paper_scenes(), **relational_scenes()}
    out: dict[str, Any] = {"generation": [], "listeners": []}
    print("   seed data (SYNTHETIC crowd), leave-one-environment-out, simulated listener:")
    settings = [(t, 1.0, 0.1, 0.5) for t in (0.3, 0.5, 0.7, 0.9)] + [
        (0.5, a, c, 0.5) for a, c in ((1.0, 0.0), (2.0, 0.1), (4.0, 0.3))
    ]
    settings += [(0.5, 1.0, 0.1, rc) for rc in (0.0, 1.0, 2.0)]
    for threshold, alpha, cost, relation_cost in settings:
        records = generation_records(
            dataset,
            scenes,
            alpha=alpha,
            cost=cost,
            threshold=threshold,
            relation_cost=relation_cost,
        )
        summary = summarise(records)
        out["generation"].append(
            {
                "threshold": threshold,
                "alpha": alpha,
                "cost": cost,
                "relation_cost": relation_cost,
                "summary": summary,
            }
        )
        print(
            f"     threshold {threshold}, alpha {alpha}, cost {cost}, relation cost "
            f"{relation_cost}:"
        )
        for method in summary:
            print(f"       {method}: {_group_cells(records, method)}")
    print("   literal vs pragmatic listener (held-out identifications):")
    for alpha in (0.5, 1.0, 2.0, 4.0):
        for protocol in ("environment", "category"):
            row = cross_validate_listeners(dataset, protocol, alpha=alpha, cost=0.1)
            out["listeners"].append(row)
            lit, prag = row["literal"], row["pragmatic"]
            print(
                f"     alpha {alpha} {protocol:<11}: literal t_lklh {lit['t_lklh'] * 100:.1f}% "
                f"KL {lit['kl']:.3f} top-1 {lit['top1'] * 100:.1f}% | pragmatic t_lklh "
                f"{prag['t_lklh'] * 100:.1f}% KL {prag['kl']:.3f} top-1 {prag['top1'] * 100:.1f}%"
            )
    return out


def run(quick: bool) -> dict[str, Any]:
    """Latency per environment size; with the full run, the seed-data sweeps."""
    print("   latency (best of repeats; new env = features computed in the call):")
    figures: dict[str, Any] = {"latency_ms": _latency(20 if quick else 200)}
    figures["relational_latency_ms"] = _relational_latency(20 if quick else 200)
    if not quick:
        figures["seed"] = _seed_sweeps()
    return figures
