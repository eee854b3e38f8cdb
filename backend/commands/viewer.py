"""``deixis viewer``: the live 3D demo (viser) on its own: the PR2, the table and the blocks."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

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
    parser.add_argument(
        "--no-shadows", action="store_true", help="faster in browsers without a GPU"
    )


def _check_port(port: int | None) -> int:
    if port is None:
        from backend.settings import get_settings

        return get_settings().demo_port
    if not 1 <= port <= 65535:
        raise CommandError(f"--port must be in 1..65535, got {port}")
    return port


def _model_source(path: Path | None) -> Any:
    """The model given with --model, else a source reading the database's active model per run."""
    from backend.identification.model import IdentificationModel, ModelFileError

    if path is None:
        return active_model_source()
    try:
        return IdentificationModel.load(path)
    except ModelFileError as exc:
        raise CommandError(str(exc)) from None


def active_model_source() -> Callable[[], Any]:
    """A callable returning the database's active model (None before the first is trained)."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import SQLAlchemyError

    from annotation_db.session import make_engine, make_session_factory
    from backend.services.models import seed_model
    from backend.services.registry import ModelRegistry
    from backend.settings import get_settings

    url = get_settings().resolved_database_url
    database = make_url(url).database
    registry = ModelRegistry()
    factory = None

    def current() -> Any:
        nonlocal factory
        if make_url(url).get_backend_name() == "sqlite" and not Path(database or "").is_file():
            # The game has not created the database yet (do not create it here): the model
            # trained on the synthetic seed data stands in, as for `deixis identify`.
            settings = get_settings()
            if settings.seed_source not in ("sim", "auto"):
                return None
            return seed_model(settings.data_dir)
        factory = factory or make_session_factory(make_engine(url))
        try:
            registry.load_active(factory)
        except SQLAlchemyError:
            return None
        served = registry.current
        return served.model if served is not None else None

    return current


def run(args: argparse.Namespace) -> int:
    """Start the view and serve until Ctrl-C."""
    from sim.scene import SceneError, load_scene
    from sim.viewer import start_viewer

    port = _check_port(args.port)
    model = _model_source(args.model)
    try:
        scene = load_scene(args.scene) if args.scene is not None else None
    except SceneError as exc:
        raise CommandError(str(exc)) from None
    try:
        viewer = start_viewer(
            args.host, port, scene, model, with_robot=not args.no_robot, shadows=not args.no_shadows
        )
    except OSError as exc:
        raise CommandError(f"cannot serve on {args.host}:{port}: {exc}") from None
    print(f"Deixis live view on http://{args.host}:{port} (Ctrl-C to stop)", flush=True)
    viewer.serve_forever()
    return 0
