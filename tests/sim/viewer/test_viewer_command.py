"""``deixis viewer``: bad input exits 2 with one line; good input serves the live view."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from backend.cli import main
from backend.identification.model import IdentificationModel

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


def test_without_model_flag_the_databases_active_model_is_used(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, synthetic_model: IdentificationModel
) -> None:
    from annotation_db.migrate import upgrade
    from annotation_db.models import ModelVersion
    from annotation_db.session import make_engine, make_session_factory, transaction
    from backend.commands.viewer import active_model_source
    from backend.settings import get_settings

    monkeypatch.setenv("DEIXIS_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("DEIXIS_SEED_SOURCE", "none")  # no seed model to stand in
    monkeypatch.delenv("DEIXIS_DATABASE_URL", raising=False)
    get_settings.cache_clear()
    try:
        source = active_model_source()
        assert source() is None  # no database yet
        assert not (tmp_path / "deixis.db").exists()
        engine = make_engine(get_settings().resolved_database_url)
        upgrade(engine)
        assert source() is None  # a database, but no model trained
        with transaction(make_session_factory(engine)) as session:
            session.add(ModelVersion(
                version="v1", parameters=synthetic_model.to_dict(), training_hash="0" * 64,
                training_selection_ids=[], n_identifications=0, include_synthetic=True,
                metrics={}, active=True,
            ))
        model = source()
        assert model is not None
        np.testing.assert_allclose(model.coef_, synthetic_model.coef_)
        engine.dispose()
    finally:
        get_settings.cache_clear()
