"""``deixis backup`` / ``deixis restore`` edge cases: overwrite, other databases, a crashed
store's un-checkpointed WAL (kept in the .bak, never replayed onto the restored copy)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from annotation_db.backup import BackupError, backup_database, restore_database, sqlite_path
from backend.bench.reliability import integrity, open_db, stored_client_ids
from backend.cli import main
from backend.settings import get_settings


def _deixis(args: list[str], data_dir: Path, monkeypatch: pytest.MonkeyPatch) -> int:
    monkeypatch.setenv("DEIXIS_DATA_DIR", str(data_dir))
    get_settings.cache_clear()
    try:
        return main(args)
    finally:
        get_settings.cache_clear()


def test_backup_is_one_checked_file_and_refuses_to_overwrite(
    data_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "copy.db"
    assert _deixis(["backup", str(out)], data_dir, monkeypatch) == 0
    assert "integrity ok" in capsys.readouterr().out
    with open_db(out) as connection:
        assert connection.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    assert not Path(f"{out}-wal").exists() and not out.with_name("copy.db.partial").exists()
    assert stored_client_ids(out) == stored_client_ids(data_dir / "deixis.db")
    assert _deixis(["backup", str(out)], data_dir, monkeypatch) == 2
    assert "pass --force" in capsys.readouterr().err
    assert _deixis(["backup", "--force", str(out)], data_dir, monkeypatch) == 0
    with pytest.raises(BackupError, match="must not be the live database"):
        backup_database(data_dir / "deixis.db", data_dir / "deixis.db")


def test_other_databases_are_sent_to_their_own_tools() -> None:
    with pytest.raises(BackupError, match="pg_dump"):
        sqlite_path("postgresql+psycopg://u@127.0.0.1/deixis")
    with pytest.raises(BackupError, match="names no SQLite file"):
        sqlite_path("sqlite://")


CRASH = """
import os, sqlite3, sys
c = sqlite3.connect(sys.argv[1], isolation_level=None)
c.execute("PRAGMA journal_mode=WAL")
c.execute("PRAGMA wal_autocheckpoint=0")
c.execute("UPDATE selections SET client_id = 'wal-' || client_id WHERE id <= 5")
os._exit(0)  # no close: the change is only in the -wal file
"""


def test_restore_over_a_crashed_store_keeps_its_wal_in_the_bak_and_replays_none_of_it(
    data_dir: Path, tmp_path: Path
) -> None:
    live = data_dir / "deixis.db"
    backup = backup_database(live, tmp_path / "backup.db").path
    subprocess.run([sys.executable, "-c", CRASH, str(live)], check=True, timeout=60)
    assert Path(f"{live}-wal").stat().st_size > 0
    restored, kept = restore_database(backup, live)
    assert kept is not None
    assert sum(c.startswith("wal-") for c in stored_client_ids(kept)) == 5
    assert stored_client_ids(live) == stored_client_ids(backup)
    assert integrity(live) == ["ok"] and integrity(kept) == ["ok"]
    assert restored.selections == sum(stored_client_ids(backup).values())
