"""Perception: head-camera render and object extraction times, extraction scores, `deixis identify`.

Over the 22 paper environments (``--quick``: the first five): render time and extraction time
per 640x480 frame (medians), blocks found / missed / merged and the median mask IoU against the
renderer's segmentation; then ``deixis identify`` end to end in a subprocess for one scene and
five descriptions (start-up included), with a model fitted on SYNTHETIC simulated annotators.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
DESCRIPTIONS = ("green left", "tall", "red right", "small", "blue top")
ENTRY = "import sys; from backend.cli import main; sys.exit(main())"


def _scene_paths(quick: bool) -> list[Path]:
    from sim.generate import random_scene
    from sim.scene import paper_scene_paths

    paths = paper_scene_paths()
    if paths:
        return paths[:5] if quick else paths
    # Before the paper scenes exist: generated ones, written to a temporary folder.
    folder = Path(tempfile.mkdtemp(prefix="deixis-bench-"))
    out = []
    for seed in range(5 if quick else 22):
        rng = np.random.default_rng(seed)
        scene = random_scene(rng, int(rng.integers(3, 11)), name=f"gen{seed}")
        path = folder / f"gen{seed}.json"
        path.write_text(json.dumps(scene.to_dict()), encoding="utf-8")
        out.append(path)
    return out


def _timed(function: Any, repeats: int) -> tuple[list[float], list[float], Any]:
    """Wall-clock and CPU seconds per call (a busy machine inflates the first, not the second)."""
    wall, cpu, result = [], [], None
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        result = function()
        cpu.append(time.process_time() - start_cpu)
        wall.append(time.perf_counter() - start)
    return wall, cpu, result


def _perception(paths: list[Path], quick: bool) -> dict[str, Any]:
    from sim.camera import render
    from sim.observe import match_objects
    from sim.perception import extract_objects
    from sim.scene import load_scene
    from sim.world import build_scene, physics_client

    renders, extractions, extraction_cpu, ious = [], [], [], []
    blocks = found = missed = merged = extra = 0
    for path in paths:
        scene = load_scene(path)
        with physics_client() as client:
            bodies = build_scene(client, scene)
            render_times, _, frame = _timed(lambda c=client: render(c), 2 if quick else 3)
        extract_times, cpu_times, objects = _timed(
            lambda f=frame: extract_objects(f), 5 if quick else 20
        )
        renders += render_times
        extractions += extract_times
        extraction_cpu += cpu_times
        matching = match_objects(frame, objects, bodies)
        blocks += len(scene.blocks)
        found += len(matching.matches)
        missed += len(matching.missed)
        merged += len(matching.merged)
        extra += len(objects) - len(matching.matches)
        ious += list(matching.iou.values())
    return {
        "scenes": len(paths),
        "blocks": blocks,
        "found": found,
        "missed": missed,
        "merged_objects": merged,
        "unmatched_objects": extra,
        "median_iou": float(np.median(ious)),
        "min_iou": float(np.min(ious)),
        "render_ms_median": 1000 * statistics.median(renders),
        "extract_ms_median": 1000 * statistics.median(extractions),
        "extract_ms_p90": 1000 * float(np.percentile(extractions, 90)),
        "extract_cpu_ms_median": 1000 * statistics.median(extraction_cpu),
        "load_average": os.getloadavg()[0],
    }


def _generated_scores(count: int) -> dict[str, Any]:
    """Extraction scores on seeded random scenes of 3-10 blocks (``sim.generate``)."""
    from sim.generate import random_scene
    from sim.observe import observe_scene

    blocks = missed = merged = extra = 0
    ious: list[float] = []
    for seed in range(count):
        rng = np.random.default_rng(seed)
        scene = random_scene(rng, int(rng.integers(3, 11)))
        observation = observe_scene(scene)
        blocks += len(scene.blocks)
        missed += len(observation.missed)
        merged += len(observation.merged)
        extra += len(observation.objects) - len(observation.matches)
        ious += list(observation.iou.values())
    return {
        "scenes": count,
        "blocks": blocks,
        "missed": missed,
        "merged_objects": merged,
        "unmatched_objects": extra,
        "median_iou": float(np.median(ious)),
        "min_iou": float(np.min(ious)),
    }


def _synthetic_model(folder: Path) -> Path:
    from backend.identification.model import IdentificationModel
    from backend.identification.synthetic import random_dataset

    dataset = random_dataset(np.random.default_rng(0), 20, 10, 5)  # SYNTHETIC annotators
    path = folder / "synthetic-model.json"
    IdentificationModel(l2=1e-3).fit(dataset).save(path)
    return path


def _identify_end_to_end(scene: Path, quick: bool) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="deixis-bench-") as tmp:
        model = _synthetic_model(Path(tmp))
        command = [sys.executable, "-c", ENTRY, "identify", "--scene", str(scene), "--json"]
        command += ["--model", str(model)]
        for text in DESCRIPTIONS:
            command += ["--description", text]
        times, cpu = [], []
        for _ in range(2 if quick else 5):
            start, before = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
            result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=120)
            times.append(time.perf_counter() - start)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
            if result.returncode != 0:
                raise RuntimeError(f"deixis identify failed: {result.stderr.strip()}")
    return {
        "scene": scene.stem,
        "descriptions": len(DESCRIPTIONS),
        "identify_s_median": statistics.median(times),
        "identify_s_max": max(times),
        "identify_cpu_s_median": statistics.median(cpu),
        "runs": len(times),
    }


def run(quick: bool) -> dict[str, Any]:
    """Measure and print the perception figures."""
    paths = _scene_paths(quick)
    figures = _perception(paths, quick)
    print(
        f"   {figures['scenes']} scenes, {figures['blocks']} blocks: found {figures['found']}, "
        f"missed {figures['missed']}, merged objects {figures['merged_objects']}, "
        f"unmatched objects {figures['unmatched_objects']}"
    )
    print(
        f"   mask IoU vs the renderer's segmentation: median {figures['median_iou']:.3f}, "
        f"min {figures['min_iou']:.3f}"
    )
    print(
        f"   640x480 render (ER_TINY_RENDERER) median {figures['render_ms_median']:.1f} ms; "
        f"extraction median {figures['extract_ms_median']:.1f} ms "
        f"(p90 {figures['extract_ms_p90']:.1f} ms; CPU time median "
        f"{figures['extract_cpu_ms_median']:.1f} ms; load average {figures['load_average']:.1f})"
    )
    generated = _generated_scores(5 if quick else 50)
    figures["generated"] = generated
    print(
        f"   {generated['scenes']} random scenes (seeds 0..{generated['scenes'] - 1}), "
        f"{generated['blocks']} blocks: missed {generated['missed']}, merged objects "
        f"{generated['merged_objects']}, unmatched objects {generated['unmatched_objects']}, "
        f"IoU median {generated['median_iou']:.3f}, min {generated['min_iou']:.3f}"
    )
    figures["identify"] = _identify_end_to_end(paths[0], quick)
    ident = figures["identify"]
    print(
        f"   deixis identify, {ident['scene']}, {ident['descriptions']} descriptions, whole "
        f"process: median {ident['identify_s_median']:.2f} s, max {ident['identify_s_max']:.2f} s "
        f"over {ident['runs']} runs; CPU {ident['identify_cpu_s_median']:.2f} s (SYNTHETIC model)"
    )
    return figures
