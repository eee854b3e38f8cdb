"""Description generation: latency of the exact search, RSA, the pragmatic listener and the
Incremental Algorithm; and (full run) the generators and listeners on the seed data.

Latency: environments of 5-40 objects (SYNTHETIC features, model fitted on SYNTHETIC simulated
annotators), a fresh Environment per call (features not cached) and a cached one. The full run
then evaluates on the seed dataset (22 rendered paper scenes, SYNTHETIC crowd): the exact
generator at several singling-out thresholds, RSA at several (alpha, cost), both against the
Incremental Algorithm, with the simulated crowd as listener (leave-one-environment-out); and the
pragmatic listener's held-out t_lklh / KL / top-1 at several alpha against the literal one.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from backend.identification.describe import describe, incremental_describe
from backend.identification.environment import Environment
from backend.identification.model import IdentificationModel
from backend.identification.pragmatics import pragmatic_proba, rsa_describe
from backend.identification.synthetic import random_dataset, random_environment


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


def _seed_sweeps() -> dict[str, Any]:
    from backend.identification.describe_evaluation import generation_records, summarise
    from backend.identification.pragmatics import cross_validate_listeners
    from sim.crowd import paper_scenes
    from sim.seed import load_seed_dataset

    dataset = load_seed_dataset(progress=False)
    scenes = paper_scenes()
    out: dict[str, Any] = {"generation": [], "listeners": []}
    print("   seed data (SYNTHETIC crowd), leave-one-environment-out, simulated listener:")
    settings = [(t, 1.0, 0.1) for t in (0.3, 0.5, 0.7, 0.9)] + [
        (0.5, a, c) for a, c in ((1.0, 0.0), (2.0, 0.1), (4.0, 0.3))
    ]
    for threshold, alpha, cost in settings:
        summary = summarise(
            generation_records(dataset, scenes, alpha=alpha, cost=cost, threshold=threshold)
        )
        out["generation"].append(
            {"threshold": threshold, "alpha": alpha, "cost": cost, "summary": summary}
        )
        cells = "; ".join(
            f"{m} len {s['mean_length']:.2f} acc {s['simulated_accuracy'] * 100:.1f}% "
            f"exact {s['simulated_exact'] * 100:.1f}%"
            for m, s in summary.items()
        )
        print(f"     threshold {threshold}, alpha {alpha}, cost {cost}: {cells}")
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
    if not quick:
        figures["seed"] = _seed_sweeps()
    return figures
