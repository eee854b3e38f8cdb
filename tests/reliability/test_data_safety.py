"""Data safety: tampered models are refused and the previous one keeps serving; a backup taken
while the server takes submits restores to an intact store holding every acknowledged answer."""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from annotation_db.backup import BackupError, check_database, head_revision, restore_database
from backend.bench.reliability import (
    LiveServer,
    SubmitLog,
    integrity,
    make_players,
    open_db,
    stored_client_ids,
    submit_load,
)
from backend.cli import main
from backend.identification.model import IdentificationModel, ModelFileError
from backend.settings import get_settings


def _active_parameters(db: Path) -> dict[str, Any]:
    with open_db(db) as connection:
        text = connection.execute("SELECT parameters FROM model_versions WHERE active").fetchone()
    return json.loads(text[0])


def _tampered(parameters: dict[str, Any]) -> dict[str, Any]:
    """The same model with one weight changed and the checksum left as it was."""
    changed = json.loads(json.dumps(parameters))
    symbol = next(iter(changed["coef"]))
    changed["coef"][symbol][0] += 0.5
    return changed


def _activate_new_version(db: Path, version: str, parameters: dict[str, Any]) -> None:
    """What another replica's retrain would do: a new row, the only active one."""
    with open_db(db) as connection:
        row = connection.execute(
            "SELECT training_hash, training_selection_ids, n_identifications, include_synthetic,"
            " metrics, created_at FROM model_versions WHERE active").fetchone()
        connection.execute("UPDATE model_versions SET active = 0")
        connection.execute(
            "INSERT INTO model_versions (version, parameters, training_hash,"
            " training_selection_ids, n_identifications, include_synthetic, metrics, active,"
            " created_at) VALUES (?, ?, ?, ?, ?, ?, ?, 1, ?)",
            (version, json.dumps(parameters), *row),
        )


def test_a_tampered_version_in_the_store_is_refused_and_the_previous_one_serves(
    client: TestClient, data_dir: Path
) -> None:
    services = client.app.state.services  # type: ignore[attr-defined]
    before = services.registry.version
    db = data_dir / "deixis.db"
    _activate_new_version(db, "v99-tampered", _tampered(_active_parameters(db)))
    with pytest.raises(ModelFileError, match="checksum does not match"):
        services.registry.load_active(services.factory)
    assert services.registry.version == before
    environment = client.get("/api/environments").json()[0]["id"]
    answer = client.post("/identify", json={"description": "left", "environment_id": environment})
    assert answer.status_code == 200 and answer.json()["model_version"] == before


@pytest.mark.parametrize(
    "content",
    ["tampered", "truncated", "not json", "pickle"],
)
def test_a_tampered_or_corrupted_model_file_is_refused_with_a_clear_message(
    data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str
) -> None:
    parameters = _active_parameters(data_dir / "deixis.db")
    good = tmp_path / "good.json"
    good.write_text(json.dumps(parameters))
    assert IdentificationModel.load(str(good)).version_ == parameters["version"]
    bad = tmp_path / "bad.json"
    texts = {
        "tampered": json.dumps(_tampered(parameters)),
        "truncated": json.dumps(parameters)[:-200],
        "not json": "<html>model</html>",
    }
    if content == "pickle":
        bad.write_bytes(b"\x80\x04\x95\x10\x00\x00\x00\x00\x00\x00\x00}\x94.")
    else:
        bad.write_text(texts[content])
    with pytest.raises(ModelFileError):
        IdentificationModel.load(str(bad))
    code = main(["identify", "--model", str(bad), "--scene", str(tmp_path / "none.json"),
                 "--description", "left"])
    error = capsys.readouterr().err
    assert code == 2
    assert error.startswith("deixis identify:") and len(error.strip().splitlines()) == 1


def _deixis(args: list[str], data_dir: Path, capsys: pytest.CaptureFixture[str],
            monkeypatch: pytest.MonkeyPatch) -> tuple[int, str]:
    """Run a deixis command in this process on ``data_dir``: exit code and its output."""
    monkeypatch.setenv("DEIXIS_DATA_DIR", str(data_dir))
    get_settings.cache_clear()
    try:
        code = main(args)
    finally:
        get_settings.cache_clear()
    out = capsys.readouterr()
    return code, out.out + out.err


@pytest.mark.slow
def test_backup_during_submits_then_restore_keeps_every_acknowledged_selection(
    live_server: Callable[..., LiveServer], tmp_path: Path,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:
    server = live_server()
    backup = tmp_path / "backup.db"
    players = make_players(server.url, 6)
    log = SubmitLog()
    loader = threading.Thread(target=submit_load, args=(server.url, players, 2.5, log))
    loader.start()
    time.sleep(1.0)
    before_backup = set(log.acknowledged)
    code, said = _deixis(["backup", str(backup)], server.data_dir, capsys, monkeypatch)
    loader.join()
    assert code == 0 and "integrity ok" in said, said
    assert len(before_backup) >= 5
    assert integrity(backup) == ["ok"]
    in_backup = stored_client_ids(backup)
    assert all(in_backup[c] == 1 for c in before_backup)
    code, said = _deixis(["restore", str(backup)], server.data_dir, capsys, monkeypatch)
    assert code == 2 and "stop it, then restore" in said
    server.stop()
    live_ids = stored_client_ids(server.db_path)
    code, said = _deixis(["restore", str(backup)], server.data_dir, capsys, monkeypatch)
    assert code == 0, said
    restored = stored_client_ids(server.db_path)
    assert integrity(server.db_path) == ["ok"]
    assert check_database(server.db_path).revision == head_revision()
    assert restored == in_backup
    assert all(restored[c] == 1 for c in before_backup)
    kept = server.db_path.with_name("deixis.db.bak")
    assert stored_client_ids(kept) == live_ids  # the replaced store, whole
    assert set(restored) <= set(live_ids) and all(live_ids[c] == 1 for c in log.acknowledged)


def test_restore_refuses_a_corrupted_or_foreign_file_and_keeps_the_store(
    data_dir: Path, tmp_path: Path
) -> None:
    live = data_dir / "deixis.db"
    rows = stored_client_ids(live)
    corrupted = tmp_path / "corrupted.db"
    corrupted.write_bytes(live.read_bytes())
    with corrupted.open("r+b") as f:  # scribble over pages past the header
        f.seek(8192)
        f.write(os.urandom(16384))
    foreign = tmp_path / "foreign.db"
    with open_db(foreign) as connection:
        connection.execute("CREATE TABLE t (x)")
    old = tmp_path / "old.db"
    with open_db(old) as connection:
        with open_db(live) as source:
            tables = source.execute("SELECT group_concat(sql, ';') FROM sqlite_master "
                                    "WHERE type = 'table'").fetchone()[0]
        connection.executescript(tables)
        connection.execute("INSERT INTO alembic_version VALUES ('0001')")
    for path, words in ((corrupted, "integrity_check|not a readable"),
                        (foreign, "not a Deixis store"), (old, "schema revision 0001"),
                        (tmp_path / "missing.db", "does not exist")):
        with pytest.raises(BackupError, match=words):
            restore_database(path, live)
    assert stored_client_ids(live) == rows
    assert not live.with_name("deixis.db.bak").exists()
    assert check_database(live).revision == head_revision()


def test_a_server_starting_on_a_tampered_active_version_serves_the_previous_one(
    data_dir: Path,
) -> None:
    from backend.services.bootstrap import start_services

    from .conftest import app_settings

    db = data_dir / "deixis.db"
    with open_db(db) as connection:
        previous = connection.execute("SELECT version FROM model_versions WHERE active"
                                      ).fetchone()[0]
    _activate_new_version(db, "v99-tampered", _tampered(_active_parameters(db)))
    said: list[str] = []
    services = start_services(app_settings(data_dir), say=said.append)
    try:
        assert services.registry.version == previous
        assert any("v99-tampered" in line for line in said)
    finally:
        services.close()
