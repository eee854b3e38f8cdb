"""Simulated PR2: grasp success, KOMO solve time and description-to-motion time on random scenes.

Each of 50 seeded random scenes (3-10 blocks, ``sim.generate``) gets a description naming one of
its blocks by colour, runs the whole pipeline (head camera, extraction, a model trained on
synthetic identifications, grasp heuristic, KOMO, physics) and counts a success when the block the
model identified was lifted and held for 2 s. As in the live view, the robot looks at the table
when the scene is loaded (``DemoSession.look``, timed as ``look_s``) and the description comes
after; "description to first arm motion" is measured from the description, and "look + description
to motion" adds the look (what ``deixis demo --headless`` pays, where both come together). Then a
grid over the workspace checks reach: KOMO must find a grasp of a cube and a standing bar at each
grid point.

Before / after in one run: with ``DEIXIS_GRASP_BASELINE=DIR`` (a checkout of an older commit,
e.g. ``git archive <commit> | tar -x -C DIR``), each scene is also run by that checkout's code in
a worker process, the two alternating scene by scene so that both see the same machine load; the
baseline's description-to-motion figures and the ratios are printed beside the current ones.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

SCENES = 50
QUICK_SCENES = 3
BLOCKS = (3, 10)
COLOR_WORDS = ("red", "green", "blue", "yellow", "white")
GRID = 5
QUICK_GRID = 2
BASELINE_ENV = "DEIXIS_GRASP_BASELINE"

#: The baseline worker: the old checkout's own pipeline, scene seeds on stdin, one JSON line out
#: per scene (only names every version of this benchmark has).
_BASELINE_WORKER = """
import json, sys
import numpy as np
from backend.bench.grasp import BLOCKS, _description, _model
from sim.generate import random_scene
from sim.robot.pipeline import DemoSession
model = _model()
print("ready", flush=True)
for line in sys.stdin:
    seed = int(line)
    rng = np.random.default_rng(1000 + seed)
    scene = random_scene(rng, int(rng.integers(BLOCKS[0], BLOCKS[1] + 1)))
    text = _description(rng, scene)
    with DemoSession(scene, seed) as session:
        result = session.run(text, model, model.lexicon_.parse(text))
    timings = result.timings
    print(json.dumps({"to_motion_s": timings.get("to_first_motion_s"),
                      "plan_s": timings.get("planning_s"), "success": result.success}), flush=True)
"""


def _model() -> Any:
    from backend.identification.model import IdentificationModel
    from backend.identification.synthetic import random_dataset

    data = random_dataset(np.random.default_rng(0), 30, descriptions_per_environment=20)
    return IdentificationModel().fit(data)


def _description(rng: np.random.Generator, scene: Any) -> str:
    """The colour word of one of the scene's painted blocks (wood has none: then 'tall')."""
    colours = [b.color for b in scene.blocks if b.color in COLOR_WORDS]
    return str(rng.choice(colours)) if colours else "tall"


def _episode(scene: Any, text: str, model: Any, seed: int) -> tuple[Any, float]:
    """Load the scene, look at it, then run the description; the result and the look's time."""
    from sim.robot.pipeline import DemoSession

    with DemoSession(scene, seed) as session:
        started = time.perf_counter()
        session.look()
        look_s = time.perf_counter() - started
        return session.run(text, model, model.lexicon_.parse(text)), look_s


class Baseline:
    """An older checkout's pipeline in a worker process, one scene per :meth:`run`."""

    def __init__(self, checkout: Path) -> None:
        if not (checkout / "sim" / "robot" / "pipeline.py").is_file():
            raise SystemExit(f"{BASELINE_ENV}={checkout} is not a Deixis checkout (no sim/robot)")
        from backend.settings import get_settings

        data_dir = Path(get_settings().data_dir).resolve()  # shares the converted PR2
        env = dict(os.environ, PYTHONPATH=str(checkout), DEIXIS_DATA_DIR=str(data_dir))
        self.process = subprocess.Popen(
            [sys.executable, "-c", _BASELINE_WORKER], cwd=checkout, env=env, text=True,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        if self._line() != "ready":
            raise SystemExit(f"the baseline in {checkout} did not start")

    def _line(self) -> str:
        assert self.process.stdout is not None
        return self.process.stdout.readline().strip()

    def run(self, seed: int) -> dict[str, Any]:
        """The baseline's figures for scene ``seed``."""
        assert self.process.stdin is not None
        self.process.stdin.write(f"{seed}\n")
        self.process.stdin.flush()
        return dict(json.loads(self._line()))

    def close(self) -> None:
        """End the worker."""
        assert self.process.stdin is not None
        self.process.stdin.close()
        self.process.wait(timeout=60)


def _episodes(n: int, model: Any, baseline: Baseline | None = None) -> list[dict[str, Any]]:
    from sim.generate import random_scene

    rows = []
    for seed in range(n):
        rng = np.random.default_rng(1000 + seed)
        scene = random_scene(rng, int(rng.integers(BLOCKS[0], BLOCKS[1] + 1)))
        text = _description(rng, scene)
        old = baseline.run(seed) if baseline is not None and seed % 2 == 0 else None
        result, look_s = _episode(scene, text, model, seed)
        if baseline is not None and seed % 2 == 1:  # alternate who goes first
            old = baseline.run(seed)
        to_motion = result.timings.get("to_first_motion_s")
        plan = result.plan.summary() if result.plan else {}
        rows.append(
            {
                "seed": seed,
                "blocks": len(scene.blocks),
                "description": text,
                "identified": result.identified,
                "is_block": result.identified in scene.block_ids,
                "planned": result.plan is not None,
                "success": result.success,
                "solve_s": result.plan.solve_s if result.plan else None,
                "plan_s": result.timings.get("planning_s"),
                "to_motion_s": to_motion,
                "look_s": look_s,
                "look_to_motion_s": look_s + to_motion if to_motion is not None else None,
                "perception_reused": result.perception_reused,
                "path_solves": plan.get("tries"),
                "waypoint_checks": plan.get("checks"),
                "baseline": old,
                "error": result.error,
            }
        )
        print(
            f"   scene {seed:2d}: {len(scene.blocks):2d} blocks, {text!r:9} -> "
            f"{result.identified} grasped {result.grasped} "
            f"{'ok' if result.success else 'FAIL'} {result.error or ''}"
        )
    return rows


def _reach_grid(n: int) -> dict[str, Any]:
    """KOMO plans for a cube and a standing bar at n x n points spanning the workspace."""
    from sim.robot.motion import PlanningError, plan_grasp
    from sim.scene import WORKSPACE

    shapes = {"cube": (0.04, 0.04, 0.04), "standing": (0.04, 0.04, 0.10)}
    xs = np.linspace(-WORKSPACE.half_x + 0.03, WORKSPACE.half_x - 0.03, n)
    ys = np.linspace(-WORKSPACE.half_y + 0.03, WORKSPACE.half_y - 0.03, n)
    failed, total = [], 0
    for name, size in shapes.items():
        for x in xs:
            for y in ys:
                total += 1
                try:
                    plan_grasp(_box_points((x, y), size))
                except PlanningError:
                    failed.append(f"{name} at ({x:+.2f}, {y:+.2f})")
    return {"grid_points": total, "unreachable": failed}


def _box_points(xy: tuple[float, float], size: tuple[float, float, float]) -> np.ndarray:
    """Top and front-face points of an axis-aligned box on the table."""
    sx, sy, sz = size
    u, v = np.meshgrid(np.linspace(-0.5, 0.5, 12), np.linspace(-0.5, 0.5, 12))
    top = np.column_stack([u.ravel() * sx, v.ravel() * sy, np.full(u.size, sz)])
    front = np.column_stack([u.ravel() * sx, np.full(u.size, -sy / 2), (v.ravel() + 0.5) * sz])
    return np.vstack([top, front]) + np.array([xy[0], xy[1], 0.0])


def _baseline_figures(
    rows: list[dict[str, Any]], to_motion: list[float], look_to_motion: list[float]
) -> dict[str, Any]:
    """The baseline's description-to-motion median and p90, and the current ones' ratios."""
    old = [r["baseline"]["to_motion_s"] for r in rows if r["baseline"]["to_motion_s"] is not None]
    median, p90 = _quantile(old, 0.5), _quantile(old, 0.9)
    return {
        "to_first_motion_median_s": median,
        "to_first_motion_p90_s": p90,
        "success": sum(bool(r["baseline"]["success"]) for r in rows),
        "ratio_median": _quantile(to_motion, 0.5) / median,
        "ratio_p90": _quantile(to_motion, 0.9) / p90,
        "look_ratio_median": _quantile(look_to_motion, 0.5) / median,
        "look_ratio_p90": _quantile(look_to_motion, 0.9) / p90,
    }


def _quantile(values: list[float], q: float) -> float:
    return float(np.quantile(np.asarray(values), q)) if values else float("nan")


def run(quick: bool) -> dict[str, Any]:
    """Run the episodes and the reach grid; print and return the figures."""
    started = time.perf_counter()
    checkout = os.environ.get(BASELINE_ENV)
    baseline = Baseline(Path(checkout).resolve()) if checkout else None
    try:
        rows = _episodes(QUICK_SCENES if quick else SCENES, _model(), baseline)
    finally:
        if baseline is not None:
            baseline.close()
    reachable = [r for r in rows if r["planned"] and r["is_block"]]
    solve = [r["solve_s"] for r in rows if r["solve_s"] is not None]
    to_motion = [r["to_motion_s"] for r in rows if r["to_motion_s"] is not None]
    look_to_motion = [r["look_to_motion_s"] for r in rows if r["look_to_motion_s"] is not None]
    planning = [r["plan_s"] for r in rows if r["planned"]]
    figures = {
        "scenes": len(rows),
        "identified_a_block": sum(r["is_block"] for r in rows),
        "planned": sum(r["planned"] for r in rows),
        "grasp_success_of_reachable": (
            sum(r["success"] for r in reachable) / len(reachable) if reachable else float("nan")
        ),
        "komo_solve_median_s": statistics.median(solve) if solve else float("nan"),
        "komo_solve_p90_s": _quantile(solve, 0.9),
        "planning_median_s": statistics.median(planning) if planning else float("nan"),
        "planning_p90_s": _quantile(planning, 0.9),
        "to_first_motion_median_s": statistics.median(to_motion) if to_motion else float("nan"),
        "to_first_motion_p90_s": _quantile(to_motion, 0.9),
        "look_to_motion_median_s": _quantile(look_to_motion, 0.5),
        "look_to_motion_p90_s": _quantile(look_to_motion, 0.9),
        "look_median_s": _quantile([r["look_s"] for r in rows], 0.5),
        "perception_reused": sum(r["perception_reused"] for r in rows),
        "episodes": rows,
    }
    if baseline is not None:
        figures["baseline"] = _baseline_figures(rows, to_motion, look_to_motion)
    figures["reach"] = _reach_grid(QUICK_GRID if quick else GRID)
    figures["wall_s"] = time.perf_counter() - started
    print(
        f"   grasp success {figures['grasp_success_of_reachable']:.1%} of "
        f"{len(reachable)} reachable targets ({figures['planned']}/{len(rows)} planned); "
        f"KOMO solve median {figures['komo_solve_median_s']:.3f} s, "
        f"p90 {figures['komo_solve_p90_s']:.3f} s (the accepted solve; with fallbacks: median "
        f"{figures['planning_median_s']:.2f} s, p90 {figures['planning_p90_s']:.2f} s); "
        "description to first arm motion median "
        f"{figures['to_first_motion_median_s']:.2f} s, "
        f"p90 {figures['to_first_motion_p90_s']:.2f} s "
        f"(the look's frame reused in {figures['perception_reused']}/{len(rows)}); "
        f"look + description to motion median {figures['look_to_motion_median_s']:.2f} s, "
        f"p90 {figures['look_to_motion_p90_s']:.2f} s"
    )
    if "baseline" in figures:
        b = figures["baseline"]
        print(
            f"   baseline {checkout}: description to first arm motion median "
            f"{b['to_first_motion_median_s']:.2f} s, p90 {b['to_first_motion_p90_s']:.2f} s, "
            f"grasped {b['success']}/{len(rows)}; ratios now / baseline: median "
            f"{b['ratio_median']:.2f}, p90 {b['ratio_p90']:.2f} (look + description: median "
            f"{b['look_ratio_median']:.2f}, p90 {b['look_ratio_p90']:.2f})"
        )
    reach = figures["reach"]
    print(
        f"   reach: {reach['grid_points'] - len(reach['unreachable'])}/{reach['grid_points']} "
        f"workspace grid grasps planned; unreachable: {reach['unreachable'] or 'none'}"
    )
    return figures
