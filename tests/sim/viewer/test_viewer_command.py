"""``deixis viewer``: bad input exits 2 with one line; good input serves the live view."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from backend.cli import main

ROOT = Path(__file__).resolve().parents[3]


def test_missing_scene_file_exits_2_with_a_reason(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["viewer", "--scene", "/no/such/scene.json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["deixis viewer: scene file /no/such/scene.json does not exist"]


def test_invalid_scene_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"blocks": [{"id": "a", "color": "purple", "size": [0.05, 0.05, 0.05], '
                   '"position": [0, 0]}]}')
    assert main(["viewer", "--scene", str(bad)]) == 2
    assert "'color' must be one of" in capsys.readouterr().err


def test_unreadable_model_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = tmp_path / "model.json"
    model.write_text("not json")
    assert main(["viewer", "--model", str(model)]) == 2
    assert str(model) in capsys.readouterr().err


def test_bad_port_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["viewer", "--port", "70000"]) == 2
    assert "--port must be in 1..65535" in capsys.readouterr().err


def test_the_command_serves_the_viewer_page(free_port: int, tmp_path: Path) -> None:
    env = {**os.environ, "DEIXIS_DATA_DIR": str(tmp_path)}  # no database: no model, no problem
    command = [sys.executable, "-m", "backend.cli", "viewer", "--no-robot", "--port"]
    command.append(str(free_port))
    process = subprocess.Popen(
        command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        page = _get_when_up(f"http://127.0.0.1:{free_port}/", timeout=60.0)
        assert "<html" in page.lower()
        assert process.poll() is None
        assert not (tmp_path / "deixis.db").exists(), "the viewer must not create the database"
    finally:
        process.terminate()
        process.wait(timeout=20)


def _get_when_up(url: str, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=5) as response:
                return response.read().decode("utf-8", "replace")
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.3)
