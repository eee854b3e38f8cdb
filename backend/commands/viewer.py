"""``deixis viewer``: the live 3D demo (viser) on its own: the PR2, the table and the blocks."""

from __future__ import annotations

import argparse
from pathlib import Path

from backend.cli import CommandError

NAME = "viewer"
HELP = "run the live 3D demo view (viser): type a description, watch the PR2 grasp the block"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The viewer's options."""
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    parser.add_argument(
        "--port", type=int, default=None, help="port (default: DEIXIS_DEMO_PORT, else 8080)"
    )
    parser.add_argument("--scene", type=Path, help="scene JSON file to start with (default: e1_1)")
    parser.add_argument("--model", type=Path, help="identification model JSON (default: current)")
    parser.add_argument("--no-robot", action="store_true", help="show the blocks without the PR2")


def _check_port(port: int | None) -> int:
    if port is None:
        from backend.settings import get_settings

        return get_settings().demo_port
    if not 1 <= port <= 65535:
        raise CommandError(f"--port must be in 1..65535, got {port}")
    return port


def _check_model(path: Path | None) -> Path | None:
    if path is not None and not path.is_file():
        raise CommandError(f"--model {path}: no such file; give a saved model JSON file")
    return path


def run(args: argparse.Namespace) -> int:
    """Start the view and serve until Ctrl-C."""
    from sim.scene import SceneError, load_scene
    from sim.viewer import start_viewer

    port = _check_port(args.port)
    model = _check_model(args.model)
    try:
        scene = load_scene(args.scene) if args.scene is not None else None
    except SceneError as exc:
        raise CommandError(str(exc)) from None
    try:
        viewer = start_viewer(args.host, port, scene, model, with_robot=not args.no_robot)
    except OSError as exc:
        raise CommandError(f"cannot serve on {args.host}:{port}: {exc}") from None
    print(f"Deixis live view on http://{args.host}:{port} (Ctrl-C to stop)", flush=True)
    viewer.serve_forever()
    return 0
