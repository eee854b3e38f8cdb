"""Live 3D view: frame cost and the time from Go to each pipeline stage (sim/viewer_bench.py)."""

from __future__ import annotations

from typing import Any


def run(quick: bool) -> dict[str, Any]:
    """Run the viewer benchmark (imported lazily: it starts viser and pybullet)."""
    from sim.viewer_bench import run as run_viewer_bench

    return run_viewer_bench(quick)
