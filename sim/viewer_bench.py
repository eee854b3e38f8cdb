"""Figures of the live view: cost of a rendered frame, and how fast a description is answered.

``python -m sim.viewer_bench [--quick]``; ``run(quick)`` has the signature of a ``deixis bench``
module (``backend/bench/<name>.py``), so the lead can wire it in with a one-line module.
SYNTHETIC model: fitted on simulated annotators (no human data), as in the tests.
"""

from __future__ import annotations

import argparse
import functools
import socket
import time
from typing import Any

import numpy as np
import viser

from sim.generate import random_scene
from sim.scene import Scene
from sim.viewer import DemoViewer


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _synthetic_model() -> Any:
    from backend.identification.model import IdentificationModel
    from backend.identification.synthetic import random_dataset

    return IdentificationModel(l2=1e-3).fit(random_dataset(np.random.default_rng(0), 40))


def _same(scene: Scene) -> Scene:
    return scene


def frame_costs(viewer: DemoViewer, frames: int) -> dict[str, float]:
    """Milliseconds per rendered frame when every block and joint moved, and when nothing did."""
    q = viewer._read_joint_angles()
    if q is None or viewer.urdf is None:
        raise ValueError("frame costs need the viewer with the robot")
    moving, full, idle = [], [], []
    for k in range(frames):
        viewer._sent_joints, viewer._sent_poses = None, {}
        t = time.perf_counter()
        viewer.render_frame()
        moving.append(time.perf_counter() - t)
        t = time.perf_counter()
        viewer.urdf.urdf.update_cfg(q + 1e-3 * (k % 2))  # viser's own update of every joint frame
        full.append(time.perf_counter() - t)
        t = time.perf_counter()
        viewer.render_frame()
        idle.append(time.perf_counter() - t)
    ms = {"frame_moving": moving, "viser_urdf_update_cfg": full, "frame_idle": idle}
    return {
        f"{name}_ms_{stat}": round(1000 * float(fn(v)), 2)
        for name, v in ms.items()
        for stat, fn in (("median", np.median), ("p90", lambda a: np.percentile(a, 90)))
    }


def description_latency(viewer: DemoViewer, scenes: int) -> dict[str, Any]:
    """Go -> probabilities drawn -> plan drawn -> arm executing -> done, over seeded scenes."""
    rows: list[dict[str, Any]] = []
    for seed in range(scenes):
        scene = random_scene(np.random.default_rng(seed), 5)
        viewer.request_scene(functools.partial(_same, scene))
        viewer.wait_idle(120)
        color = scene.blocks[0].color or "red"
        viewer.submit(color)
        viewer.wait_idle(300)
        run = dict(viewer.last_run)
        result = run.pop("result", None)
        run["success"] = bool(result is not None and result.success)
        rows.append(run)
    out: dict[str, Any] = {"scenes": scenes, "grasped": sum(r["success"] for r in rows)}
    for key in ("probabilities_s", "plan_s", "execution_s", "done_s"):
        values = [r[key] for r in rows if key in r]
        if values:
            out[f"{key[:-2]}_s_median"] = round(float(np.median(values)), 2)
            out[f"{key[:-2]}_s_max"] = round(float(np.max(values)), 2)
    return out


def run(quick: bool) -> dict[str, Any]:
    """Measure and print the live view's figures; ``quick``: fewer frames and one scene."""
    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    viewer = DemoViewer(server, random_scene(np.random.default_rng(0), 5), model=_synthetic_model())
    try:
        figures = frame_costs(viewer, 10 if quick else 60)
        figures.update(description_latency(viewer, 1 if quick else 5))
    finally:
        viewer.close()
        server.stop()
    print("viewer (SYNTHETIC model; one colour word per scene, 5 blocks):")
    for key, value in figures.items():
        print(f"  {key}: {value}")
    return figures


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    run(parser.parse_args().quick)
