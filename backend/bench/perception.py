"""Perception: head-camera render and object extraction times, extraction scores, `deixis identify`.

Over the 22 paper environments (``--quick``: the first five): render time and extraction time
per 640x480 frame (medians), blocks found / missed / merged and the median mask IoU against the
renderer's segmentation; the same scores on random scenes, on the six relational scenes (three
stacks) and on random scenes with stacks (:func:`random_stack_scene`, stacks of different and of
the same colour), with the extraction time of the stack scenes with and without stack splitting;
then ``deixis identify`` end to end in a subprocess for one scene and five descriptions
(start-up included), with a model fitted on SYNTHETIC simulated annotators.
"""

from __future__ import annotations

import dataclasses
import json
import math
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

from sim.scene import COLORS, Block, Scene, parse_scene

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


# ----------------------------------------------------------------------------- stacks

#: Sides (x, y) and height of a block put on another one, metres.
TOP_SIDE_RANGE = (0.02, 0.06)
TOP_HEIGHT_RANGE = (0.02, 0.06)


def random_stack_scene(
    rng: np.random.Generator,
    same_colour: bool = False,
    name: str | None = None,
    min_ledge: float = 0.0,
) -> Scene:
    """A random scene (``sim.generate``, 3-6 blocks) with blocks put on 1-2 of them, sometimes a
    third block on top: random sizes, offsets and yaw, the footprint ``min_ledge`` or more inside
    the support's top face; each upper block's colour differs from its support's
    (``same_colour``: equals it). Valid for ``sim.scene``; the same ``rng`` seed gives the same
    scene."""
    from sim.generate import random_scene

    base = random_scene(rng, int(rng.integers(3, 7)))
    blocks = list(base.blocks)
    for support in base.blocks[: int(rng.integers(1, 3))]:
        top = _block_on(rng, support, _next_id(blocks), same_colour, min_ledge)
        if top is None:
            continue
        blocks.append(top)
        if rng.random() < 0.3:
            third = _block_on(rng, top, _next_id(blocks), same_colour, min_ledge)
            blocks.extend([third] if third is not None else [])
    data: dict[str, Any] = {"blocks": [b.to_dict() for b in blocks]}
    if name is not None:
        data["name"] = name
    return parse_scene(data)


def _next_id(blocks: list[Block]) -> str:
    return chr(ord("a") + len(blocks))


def _block_on(
    rng: np.random.Generator, support: Block, block_id: str, same_colour: bool, min_ledge: float
) -> Block | None:
    """A random block whose footprint lies ``min_ledge`` inside ``support``'s top (None if none
    fits)."""
    c, s = math.cos(math.radians(support.yaw)), math.sin(math.radians(support.yaw))
    to_world = np.array([[c, s], [-s, c]])
    half = np.array(support.size[:2]) / 2
    colours = [k for k in COLORS if (k == support.color) == same_colour]
    colour = colours[int(rng.integers(len(colours)))] if len(colours) > 1 else colours[0]
    largest = min(TOP_SIDE_RANGE[1], float(max(support.size[:2])) - 2 * min_ledge)
    if largest < TOP_SIDE_RANGE[0]:
        return None
    for _ in range(100):
        sx, sy = (round(float(rng.uniform(TOP_SIDE_RANGE[0], largest)), 3) for _ in range(2))
        sz = round(float(rng.uniform(*TOP_HEIGHT_RANGE)), 3)
        yaw = round(float(rng.uniform(0.0, 180.0)), 1)
        centred = Block(block_id, (sx, sy, sz), support.position, yaw, colour, None, support.id)
        extent = np.abs((centred.footprint() - support.position) @ to_world.T).max(axis=0)
        room = half - min_ledge - extent
        if np.any(room <= 0):
            continue
        x, y = np.asarray(support.position) + rng.uniform(-room, room) @ to_world
        block = dataclasses.replace(centred, position=(round(float(x), 3), round(float(y), 3)))
        local = (block.footprint() - np.asarray(support.position)) @ to_world.T
        if np.all(np.abs(local) <= half - min_ledge + 1e-9):
            return block
    return None


def _stack_scores(scenes: list[Scene]) -> dict[str, Any]:
    """Extraction scores of scenes with stacks: every block, and the blocks in stacks."""
    from sim.observe import observe_scene

    blocks = missed = merged = extra = stacked = stacked_found = 0
    ious: list[float] = []
    stacked_ious: list[float] = []
    for scene in scenes:
        observation = observe_scene(scene)
        in_stack = {b.id for b in scene.blocks if b.on} | {b.on for b in scene.blocks if b.on}
        blocks += len(scene.blocks)
        missed += len(observation.missed)
        merged += len(observation.merged)
        extra += len(observation.objects) - len(observation.matches)
        ious += list(observation.iou.values())
        stacked += len(in_stack)
        stacked_found += len(in_stack & set(observation.matches))
        stacked_ious += [observation.iou[b] for b in in_stack if b in observation.iou]
    return {
        "scenes": len(scenes),
        "blocks": blocks,
        "stacks": sum(1 for s in scenes for b in s.blocks if b.on),
        "blocks_in_stacks": stacked,
        "blocks_in_stacks_found": stacked_found,
        "found": blocks - missed,
        "missed": missed,
        "merged_objects": merged,
        "unmatched_objects": extra,
        "median_iou": float(np.median(ious)),
        "min_iou": float(np.min(ious)),
        "stacked_median_iou": float(np.median(stacked_ious)),
        "stacked_min_iou": float(np.min(stacked_ious)),
    }


def _stack_extraction_ms(scenes: list[Scene], repeats: int) -> dict[str, float]:
    """Median extraction time (ms) of the scenes' head-camera frames, splitting on and off."""
    from sim.camera import render
    from sim.perception import DEFAULT_PARAMS, extract_objects
    from sim.world import build_scene, physics_client

    frames = []
    for scene in scenes:
        with physics_client() as client:
            build_scene(client, scene)
            frames.append(render(client))
    off = dataclasses.replace(DEFAULT_PARAMS, split_stacks=False, split_by_colour=False)
    out = {}
    for label, params in (("split_ms_median", DEFAULT_PARAMS), ("no_split_ms_median", off)):
        times = [
            t
            for f in frames
            for t in _timed(lambda f=f, p=params: extract_objects(f, p), repeats)[1]
        ]
        out[label] = 1000 * statistics.median(times)
    return out


def _stacks(quick: bool) -> dict[str, Any]:
    from sim.crowd import relational_scenes

    relational = list(relational_scenes().values())
    count = 5 if quick else 40
    out: dict[str, Any] = {"relational": _stack_scores(relational)}
    for ledge in STACK_LEDGES:
        for same in (False, True):
            scenes = [
                random_stack_scene(np.random.default_rng(s), same_colour=same, min_ledge=ledge)
                for s in range(count)
            ]
            out[_stack_key(ledge, same)] = _stack_scores(scenes)
    some = [random_stack_scene(np.random.default_rng(s)) for s in range(10)]
    out["cpu_time"] = _stack_extraction_ms(relational + some, 3 if quick else 10)
    return out


#: Random stacks with any ledge (the upper block may cover its support) and with 3 mm or more.
STACK_LEDGES = (0.0, 0.003)


def _stack_key(ledge: float, same_colour: bool) -> str:
    colours = "same_colour" if same_colour else "colours_differ"
    return f"random_stacks_{colours}_ledge_{round(ledge * 1000)}mm"


def _print_stack_scores(label: str, figures: dict[str, Any]) -> None:
    print(
        f"   {label}: {figures['scenes']} scenes, {figures['blocks']} blocks, "
        f"{figures['stacks']} stacked blocks: found {figures['found']}, missed "
        f"{figures['missed']}, merged objects {figures['merged_objects']}, unmatched objects "
        f"{figures['unmatched_objects']}; blocks in stacks found "
        f"{figures['blocks_in_stacks_found']} of {figures['blocks_in_stacks']}; "
        f"IoU median {figures['median_iou']:.3f}, min "
        f"{figures['min_iou']:.3f} (blocks in stacks: median {figures['stacked_median_iou']:.3f}, "
        f"min {figures['stacked_min_iou']:.3f})"
    )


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
    stacks = _stacks(quick)
    figures["stacks"] = stacks
    _print_stack_scores("relational scenes", stacks["relational"])
    for ledge in STACK_LEDGES:
        for same in (False, True):
            label = f"random stacks, {'same colour' if same else 'colours differ'}, ledges >= "
            _print_stack_scores(f"{label}{ledge * 1000:.0f} mm", stacks[_stack_key(ledge, same)])
    cpu = stacks["cpu_time"]
    print(
        f"   extraction CPU time, relational + 10 random stack scenes: median "
        f"{cpu['split_ms_median']:.1f} ms splitting stacks, {cpu['no_split_ms_median']:.1f} ms not"
    )
    figures["identify"] = _identify_end_to_end(paths[0], quick)
    ident = figures["identify"]
    print(
        f"   deixis identify, {ident['scene']}, {ident['descriptions']} descriptions, whole "
        f"process: median {ident['identify_s_median']:.2f} s, max {ident['identify_s_max']:.2f} s "
        f"over {ident['runs']} runs; CPU {ident['identify_cpu_s_median']:.2f} s (SYNTHETIC model)"
    )
    return figures
