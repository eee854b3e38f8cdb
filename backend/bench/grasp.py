"""Simulated PR2: grasp success, KOMO solve time and description-to-motion time on random scenes.

Each of 50 seeded random scenes (3-10 blocks, ``sim.generate``) gets a description naming one of
its blocks by colour, runs the whole pipeline (head camera, extraction, a model trained on
synthetic identifications, grasp heuristic, KOMO, physics) and counts a success when the block the
model identified was lifted and held for 2 s. Then a grid over the workspace checks reach: KOMO
must find a grasp of a cube and a standing bar at each grid point.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

SCENES = 50
QUICK_SCENES = 3
BLOCKS = (3, 10)
COLOR_WORDS = ("red", "green", "blue", "yellow", "white")
GRID = 5
QUICK_GRID = 2


def _model() -> Any:
    from backend.identification.model import IdentificationModel
    from backend.identification.synthetic import random_dataset

    data = random_dataset(np.random.default_rng(0), 30, descriptions_per_environment=20)
    return IdentificationModel().fit(data)


def _description(rng: np.random.Generator, scene: Any) -> str:
    """The colour word of one of the scene's painted blocks (wood has none: then 'tall')."""
    colours = [b.color for b in scene.blocks if b.color in COLOR_WORDS]
    return str(rng.choice(colours)) if colours else "tall"


def _episodes(n: int, model: Any) -> list[dict[str, Any]]:
    from sim.generate import random_scene
    from sim.robot.pipeline import run_headless

    rows = []
    for seed in range(n):
        rng = np.random.default_rng(1000 + seed)
        scene = random_scene(rng, int(rng.integers(BLOCKS[0], BLOCKS[1] + 1)))
        text = _description(rng, scene)
        result = run_headless(scene, text, model, model.lexicon_.parse(text), seed)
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
                "to_motion_s": result.timings.get("to_first_motion_s"),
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


def _quantile(values: list[float], q: float) -> float:
    return float(np.quantile(np.asarray(values), q)) if values else float("nan")


def run(quick: bool) -> dict[str, Any]:
    """Run the episodes and the reach grid; print and return the figures."""
    started = time.perf_counter()
    rows = _episodes(QUICK_SCENES if quick else SCENES, _model())
    reachable = [r for r in rows if r["planned"] and r["is_block"]]
    solve = [r["solve_s"] for r in rows if r["solve_s"] is not None]
    to_motion = [r["to_motion_s"] for r in rows if r["to_motion_s"] is not None]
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
        "episodes": rows,
    }
    figures["reach"] = _reach_grid(QUICK_GRID if quick else GRID)
    figures["wall_s"] = time.perf_counter() - started
    print(
        f"   grasp success {figures['grasp_success_of_reachable']:.1%} of "
        f"{len(reachable)} reachable targets ({figures['planned']}/{len(rows)} planned); "
        f"KOMO solve median {figures['komo_solve_median_s']:.3f} s, "
        f"p90 {figures['komo_solve_p90_s']:.3f} s (the accepted solve; with fallbacks: median "
        f"{figures['planning_median_s']:.2f} s, p90 {figures['planning_p90_s']:.2f} s); "
        "description to first arm motion median "
        f"{figures['to_first_motion_median_s']:.2f} s, p90 {figures['to_first_motion_p90_s']:.2f} s"
    )
    reach = figures["reach"]
    print(
        f"   reach: {reach['grid_points'] - len(reach['unreachable'])}/{reach['grid_points']} "
        f"workspace grid grasps planned; unreachable: {reach['unreachable'] or 'none'}"
    )
    return figures
