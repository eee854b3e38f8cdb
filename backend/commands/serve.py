"""``deixis serve``: the game, the admin page and the REST API under uvicorn."""

from __future__ import annotations

import argparse
import subprocess
import sys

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
    parser.add_argument(
        "--no-demo",
        action="store_true",
        help="do not start the live 3D demo (viser on DEIXIS_DEMO_PORT, default 8080) beside it",
    )


def start_demo(host: str, port: int) -> subprocess.Popen[bytes]:
    """The live 3D demo (``deixis viewer``) in a child process, so its physics and rendering
    threads never compete with the web server's hot paths for the GIL."""
    command = [sys.executable, "-m", "backend.cli", "viewer", "--host", host, "--port", str(port)]
    return subprocess.Popen(command, preexec_fn=_die_with_parent)


def _die_with_parent() -> None:
    # uvicorn re-raises SIGTERM/SIGINT after its shutdown, which ends this process before any
    # `finally` runs; the kernel's parent-death signal stops the demo child in every case.
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        pr_set_pdeathsig = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)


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

    demo: list[subprocess.Popen[bytes]] = []

    def announce() -> None:
        print(f"Deixis is serving the game at http://{host}:{port}/ (admin: /admin, API: /docs)")
        if not args.no_demo:
            demo.append(start_demo(host, settings.demo_port))
            print(f"The live 3D demo starts at http://{host}:{settings.demo_port}/ (page: /demo)")

    app = create_app(settings, on_ready=announce)
    try:
        uvicorn.run(app, host=host, port=port, log_level=args.log_level)
    finally:
        for process in demo:
            process.terminate()
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
    return 0
