"""Identification model: loss+gradient, fits per solver, 27-fold CV, predict_proba, scaling.

All data is SYNTHETIC (backend.identification.synthetic): 22 environments of 3-20 objects x 30
descriptions x 10 simulated annotators = 6,600 identifications, shaped like the paper's data.
The 66,000 and 660,000 runs use 10x and 100x as many distinct environments (not repeated
copies), each fitted in a fresh subprocess so that its peak memory is its own. These targets are
about the paper's 6,600 plain identifications. One more line fits the seed data (sim.seed, also
SYNTHETIC: the simulated crowd on the rendered scenes): its 6,600 plain identifications of the
paper environments alone, and with the 520 relational ones, which the served seed model is.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from backend.identification.evaluation import table_one
from backend.identification.lexicon import load_lexicon
from backend.identification.model import SOLVERS, IdentificationModel, Objective, compile_design
from backend.identification.synthetic import random_dataset, random_environment

DESCRIPTIONS, ANNOTATORS = 30, 10


def _best_of(function: Callable[[], object], repeats: int) -> float:
    """The fastest of ``repeats`` calls, in seconds of wall time (the least disturbed run)."""
    return _best_wall_and_cpu(function, repeats)[0]


def _best_wall_and_cpu(function: Callable[[], object], repeats: int) -> tuple[float, float]:
    """The fastest wall time and the smallest CPU time of ``repeats`` calls, in seconds.

    CPU time (this process) shows the cost without the waiting that other processes on a
    shared machine cause; wall time is what a user waits.
    """
    walls, cpus = [], []
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        function()
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    return min(walls), min(cpus)


def _paper_sized(seed: int = 0):
    return random_dataset(np.random.default_rng(seed), 22, DESCRIPTIONS, ANNOTATORS)


def _loss_and_fits(dataset, quick: bool) -> dict[str, Any]:
    lexicon = load_lexicon()
    layout = IdentificationModel().layout_for(dataset)
    design = compile_design(dataset, layout, lexicon)
    objective = Objective(design)
    beta = np.random.default_rng(0).normal(0, 0.5, layout.n_params)
    out: dict[str, Any] = {
        "identifications": len(dataset),
        "distinct_pairs": design.n_pairs,
        "rows": int(design.phi.shape[0]),
        "parameters": layout.n_params,
        "loss_grad_ms": _best_of(lambda: objective.loss_grad(beta), 50 if quick else 500) * 1e3,
        "compile_ms": _best_of(lambda: compile_design(dataset, layout, lexicon), 3 if quick else 10)
        * 1e3,
    }
    print(
        f"   6,600-identification data: {design.n_pairs} distinct (environment, description) "
        f"pairs, {design.phi.shape[0]} rows, {layout.n_params} parameters"
    )
    print(f"   loss + gradient: {out['loss_grad_ms']:.3f} ms (best of repeats)")
    print(f"   grouping + design matrix (part of every fit): {out['compile_ms']:.1f} ms")
    for solver in SOLVERS:
        model = IdentificationModel(solver=solver)
        seconds, cpu = _best_wall_and_cpu(functools.partial(model.fit, dataset), 2 if quick else 7)
        out[f"fit_{solver}_ms"] = seconds * 1e3
        out[f"fit_{solver}_cpu_ms"] = cpu * 1e3
        out[f"fit_{solver}_iterations"] = model.n_iter_
        print(
            f"   fit ({solver:6}): {seconds * 1e3:7.1f} ms (CPU {cpu * 1e3:6.1f} ms), "
            f"{model.n_iter_:4d} iterations, "
            f"mean KL {model.training_loss_:.5f}, converged {model.converged_}"
        )
    return out


def _cross_validation(dataset, quick: bool) -> dict[str, Any]:
    seconds, cpu = _best_wall_and_cpu(lambda: table_one(dataset), 1 if quick else 3)
    table = table_one(dataset)
    folds = sum(p["folds"] for p in table["protocols"].values())
    average = table["average"]
    print(
        f"   {folds}-fold cross-validation (22 environments + 5 categories): {seconds:.3f} s "
        f"(CPU {cpu:.3f} s); "
        f"t_lklh {average['t_lklh'] * 100:.1f}%, KL {average['kl']:.3f}, "
        f"top-1 {average['top1'] * 100:.1f}% (synthetic annotators)"
    )
    return {"cv_folds": folds, "cv_seconds": seconds, "cv_cpu_seconds": cpu}


def _predict_latency(model: IdentificationModel, quick: bool) -> dict[str, Any]:
    rng = np.random.default_rng(1)
    env = random_environment(rng, 10, "latency")
    model.predict_proba(env, "green left")
    calls = 2_000 if quick else 20_000
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(calls):
        model.predict_proba(env, "green left")
    warm = (time.perf_counter() - start) / calls
    warm_cpu = (time.process_time() - cpu) / calls
    fresh = [random_environment(rng, 10, f"cold{i}") for i in range(200 if quick else 2000)]
    start = time.perf_counter()
    for e in fresh:
        model.predict_proba(e, "green left")
    cold = (time.perf_counter() - start) / len(fresh)
    print(
        f"   predict_proba, 10 objects: {warm * 1e6:.1f} us (CPU {warm_cpu * 1e6:.1f} us; "
        "environment features cached), "
        f"{cold * 1e6:.1f} us (new environment)"
    )
    return {
        "predict_us": warm * 1e6,
        "predict_cpu_us": warm_cpu * 1e6,
        "predict_new_environment_us": cold * 1e6,
    }


def _seed_fits(quick: bool) -> dict[str, Any]:
    """Newton fits on the seed data: the paper subset (plain) and plain + relational."""
    from sim.seed import load_seed_dataset, seed_subset

    seed = load_seed_dataset(progress=False)
    out: dict[str, Any] = {}
    for name, data in (("paper", seed_subset(seed, "paper")), ("plain_relational", seed)):
        model = IdentificationModel()
        wall, cpu = _best_wall_and_cpu(functools.partial(model.fit, data), 1 if quick else 3)
        out[f"seed_{name}_fit_ms"] = wall * 1e3
        out[f"seed_{name}_fit_cpu_ms"] = cpu * 1e3
        out[f"seed_{name}_identifications"] = len(data)
        out[f"seed_{name}_parameters"] = int(model.coef_.size)  # relation parameters included
        out[f"seed_{name}_relation_rounds"] = int(model.relation_rounds_)
        out[f"seed_{name}_converged"] = bool(model.converged_)
    print(
        f"   seed data (SYNTHETIC crowd), newton: paper {out['seed_paper_identifications']:,} "
        f"plain in {out['seed_paper_fit_ms']:.0f} ms (CPU {out['seed_paper_fit_cpu_ms']:.0f} ms, "
        f"{out['seed_paper_parameters']} parameters); plain + relational "
        f"{out['seed_plain_relational_identifications']:,} in "
        f"{out['seed_plain_relational_fit_ms']:.0f} ms "
        f"(CPU {out['seed_plain_relational_fit_cpu_ms']:.0f} ms, "
        f"{out['seed_plain_relational_parameters']} parameters, "
        f"{out['seed_plain_relational_relation_rounds']} relation rounds, converged "
        f"{out['seed_plain_relational_converged']})"
    )
    return out


def measure_scale(n_environments: int, solvers: tuple[str, ...]) -> dict[str, Any]:
    """Generate n_environments x 30 x 10 identifications, fit with each solver, report time and
    memory (run this in a fresh process: ``python -m backend.bench.model N solver...``)."""
    start = time.perf_counter()
    dataset = random_dataset(np.random.default_rng(n_environments), n_environments)
    generated = time.perf_counter() - start
    rss_before = _current_rss_mb()
    result: dict[str, Any] = {
        "identifications": len(dataset),
        "environments": len(dataset.environments),
        "generate_seconds": generated,
        "rss_before_fit_mb": rss_before,
    }
    for solver in solvers:
        cpu = time.process_time()
        model = IdentificationModel(solver=solver).fit(dataset)
        result[f"fit_{solver}_cpu_seconds"] = time.process_time() - cpu
        result[f"fit_{solver}_seconds"] = model.fit_seconds_
        result[f"fit_{solver}_iterations"] = model.n_iter_
        result[f"fit_{solver}_converged"] = bool(model.converged_)
        result["distinct_pairs"] = model.n_pairs_
        result[f"peak_rss_after_{solver}_mb"] = _proc_status_mb("VmHWM")
    return result


def _current_rss_mb() -> float:
    return _proc_status_mb("VmRSS")


def _proc_status_mb(field: str) -> float:
    # VmRSS and VmHWM come from the same kernel counters, so peak >= current always holds
    # (getrusage's ru_maxrss is synced lazily and can read below /proc/self/statm).
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    raise RuntimeError(f"/proc/self/status has no {field}")


def _in_subprocess(n_environments: int, solvers: tuple[str, ...]) -> dict[str, Any]:
    """:func:`measure_scale` in a fresh Python process (its peak memory is the fit's own)."""
    proc = subprocess.run(
        [sys.executable, "-m", "backend.bench.model", str(n_environments), *solvers],
        capture_output=True,
        text=True,
        check=True,
    )
    return dict(json.loads(proc.stdout.strip().splitlines()[-1]))


def _scaling(quick: bool) -> dict[str, Any]:
    sizes = (22, 44) if quick else (22, 220, 2200)
    solvers = ("newton", "lbfgs")
    out: dict[str, Any] = {}
    if quick:
        print("   (quick: small sizes, in this process, so peak RSS is this process's)")
    for n_env in sizes:
        r = measure_scale(n_env, solvers) if quick else _in_subprocess(n_env, solvers)
        out[str(r["identifications"])] = r
        fits = ", ".join(
            f"{s} {r[f'fit_{s}_seconds']:.2f} s (CPU {r[f'fit_{s}_cpu_seconds']:.2f} s, "
            f"{r[f'fit_{s}_iterations']} it)"
            for s in solvers
        )
        print(
            f"   {r['identifications']:>7,} identifications ({r['environments']} environments, "
            f"{r['distinct_pairs']:,} distinct pairs): {fits}; peak RSS "
            f"{r['peak_rss_after_newton_mb']:.0f} MB after newton "
            f"({r['rss_before_fit_mb']:.0f} MB before the fit)"
        )
    base = out[min(out, key=int)]
    for r in out.values():
        if r is base:
            continue
        factor = r["identifications"] / base["identifications"]
        growth = {s: r[f"fit_{s}_seconds"] / base[f"fit_{s}_seconds"] for s in solvers}
        cpu_growth = {s: r[f"fit_{s}_cpu_seconds"] / base[f"fit_{s}_cpu_seconds"] for s in solvers}
        print(
            f"   {factor:.0f}x the identifications -> fit time "
            + ", ".join(f"x{growth[s]:.1f} wall / x{cpu_growth[s]:.1f} CPU ({s})" for s in solvers)
        )
        r["growth_vs_smallest"] = growth
        r["cpu_growth_vs_smallest"] = cpu_growth
    return out


def run(quick: bool) -> dict[str, Any]:
    """Run every measurement, print it, and return the figures."""
    load = os.getloadavg()[0]
    print(f"   machine: {os.cpu_count()} CPUs, load average {load:.1f} at the start")
    dataset = _paper_sized()
    figures: dict[str, Any] = {"load_average": load}
    figures.update(_loss_and_fits(dataset, quick))
    figures.update(_cross_validation(dataset, quick))
    figures.update(_predict_latency(IdentificationModel().fit(dataset), quick))
    figures.update(_seed_fits(quick))
    figures["scaling"] = _scaling(quick)
    return figures


if __name__ == "__main__":
    print(json.dumps(measure_scale(int(sys.argv[1]), tuple(sys.argv[2:]) or ("newton",))))
