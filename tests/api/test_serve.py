"""``deixis serve``: the real command serves the app on the given port and prints its URL."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from backend.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for_page(url: str, process: subprocess.Popen[str], seconds: float) -> bytes:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                return bytes(r.read())
        except OSError:
            assert process.poll() is None, process.stdout.read() if process.stdout else ""
            time.sleep(0.3)
    raise AssertionError(f"{url} did not answer within {seconds} s")


def _port_is_closed(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) != 0


def test_serve_starts_uvicorn_and_prints_the_url(data_dir: Path) -> None:
    port, demo_port = _free_port(), _free_port()
    env = {
        **os.environ,
        "DEIXIS_DATA_DIR": str(data_dir),
        "DEIXIS_SEED_SOURCE": "fixture",
        "DEIXIS_DEMO_PORT": str(demo_port),
    }
    process = subprocess.Popen(
        [sys.executable, "-m", "backend.cli", "serve", "--port", str(port)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        health = None
        while time.monotonic() < deadline and health is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=2) as r:
                    health = json.loads(r.read())
            except OSError:
                assert process.poll() is None, process.stdout.read() if process.stdout else ""
                time.sleep(0.2)
        assert health is not None and health["status"] == "ok" and health["model_version"]
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as page:
            assert page.status == 200
        # `make run` starts the live 3D demo beside the game: viser's client page answers.
        demo_page = _wait_for_page(f"http://127.0.0.1:{demo_port}/", process, 120)
        assert b"<html" in demo_page.lower()
    finally:
        process.terminate()
        output, _ = process.communicate(timeout=30)
    assert f"http://127.0.0.1:{port}/" in output
    assert f"http://127.0.0.1:{demo_port}/" in output
    assert _port_is_closed(demo_port)  # the demo child stops with the server


def test_bad_port_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["serve", "--port", "70000"]) == 2
    assert "--port must be in 1..65535" in capsys.readouterr().err
