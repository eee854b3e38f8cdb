"""``deixis serve``: the game, the admin page and the REST API under uvicorn."""

from __future__ import annotations

import argparse

from backend.cli import CommandError
from backend.settings import get_settings

NAME = "serve"
HELP = "serve the annotation game, the admin page and /identify (seeds the database on first start)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``deixis serve`` (defaults from DEIXIS_HOST / DEIXIS_PORT)."""
    parser.add_argument("--host", help="address to bind (default: settings.host, 127.0.0.1)")
    parser.add_argument("--port", type=int, help="port to bind (default: settings.port, 8000)")
    parser.add_argument(
        "--log-level", default="warning", choices=("critical", "error", "warning", "info", "debug")
    )


def run(args: argparse.Namespace) -> int:
    """Start uvicorn; start-up migrates, seeds on first start and trains the first model."""
    import uvicorn

    from backend.api.main import create_app

    settings = get_settings()
    host = args.host or settings.host
    port = args.port if args.port is not None else settings.port
    if not 1 <= port <= 65535:
        raise CommandError(f"--port must be in 1..65535, got {port}")
    settings = settings.model_copy(update={"host": host, "port": port})

    def announce() -> None:
        print(f"Deixis is serving the game at http://{host}:{port}/ (admin: /admin, API: /docs)")

    app = create_app(settings, on_ready=announce)
    uvicorn.run(app, host=host, port=port, log_level=args.log_level)
    return 0
