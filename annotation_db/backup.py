"""Online backup and checked restore of the SQLite store (``sqlite3.Connection.backup``).

A backup copies the database page by page through SQLite's online backup API, so it is a
consistent snapshot even while a server keeps committing (WAL content included). A restore
checks the copy first (``PRAGMA integrity_check`` and the Alembic schema revision), refuses
while a process holds the live database open, keeps the replaced database as ``<name>.bak``
and writes the copy into place through the same backup API, so no stale ``-wal`` file can be
replayed onto it.
"""

from __future__ import annotations

import os
import sqlite3
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path

from alembic.script import ScriptDirectory
from sqlalchemy.engine import make_url

from annotation_db.migrate import alembic_config

PAGES_PER_STEP = 256
LOCK_TIMEOUT_SECONDS = 10.0


class BackupError(Exception):
    """A backup or restore that cannot be done; the message says why and what to do."""


@dataclass(frozen=True)
class DatabaseCheck:
    """What a check of a database file found."""

    path: Path
    revision: str
    selections: int
    model_versions: int


def sqlite_path(url: str) -> Path:
    """The file of a ``sqlite:///`` URL; other databases have their own backup tools."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite":
        raise BackupError(
            f"backup and restore work on SQLite stores only, not {parsed.get_backend_name()}; "
            "use that server's own tools (e.g. pg_dump)"
        )
    if not parsed.database or parsed.database == ":memory:":
        raise BackupError("the database URL names no SQLite file; set DEIXIS_DATABASE_URL")
    return Path(parsed.database).resolve()


def head_revision() -> str:
    """The newest schema revision this code knows."""
    script = ScriptDirectory.from_config(alembic_config("sqlite://"))
    head = script.get_current_head()
    assert head is not None, "the store ships at least one migration"
    return head


def _connect_readonly(path: Path) -> sqlite3.Connection:
    return sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=LOCK_TIMEOUT_SECONDS)


def check_database(path: Path) -> DatabaseCheck:
    """Refuse a file that is not an intact Deixis store at this code's schema revision."""
    if not path.is_file():
        raise BackupError(f"{path} does not exist or is not a file")
    try:
        connection = _connect_readonly(path)
        try:
            integrity = [row[0] for row in connection.execute("PRAGMA integrity_check")]
            if integrity != ["ok"]:
                raise BackupError(
                    f"{path} fails PRAGMA integrity_check ({'; '.join(integrity[:3])}); "
                    "use another backup"
                )
            revision = _revision(connection, path)
            selections = connection.execute("SELECT count(*) FROM selections").fetchone()[0]
            versions = connection.execute("SELECT count(*) FROM model_versions").fetchone()[0]
        finally:
            connection.close()
    except sqlite3.DatabaseError as exc:
        raise BackupError(f"{path} is not a readable SQLite database ({exc})") from exc
    return DatabaseCheck(path, revision, int(selections), int(versions))


def _revision(connection: sqlite3.Connection, path: Path) -> str:
    try:
        rows = connection.execute("SELECT version_num FROM alembic_version").fetchall()
    except sqlite3.OperationalError as exc:
        raise BackupError(f"{path} is not a Deixis store (no schema revision: {exc})") from exc
    head = head_revision()
    if [r[0] for r in rows] != [head]:
        found = ", ".join(r[0] for r in rows) or "none"
        raise BackupError(
            f"{path} is at schema revision {found}, this code needs {head}; "
            "restore a backup made by this version, or upgrade it with "
            "'alembic -c annotation_db/alembic.ini -x url=sqlite:///FILE upgrade head'"
        )
    return head


def _copy(source: sqlite3.Connection, target: sqlite3.Connection) -> None:
    source.backup(target, pages=PAGES_PER_STEP)


def backup_database(source: Path, target: Path, overwrite: bool = False) -> DatabaseCheck:
    """Write a consistent, checked, single-file copy of ``source`` to ``target``."""
    if not source.is_file():
        raise BackupError(f"no database at {source}: start the server once or set DEIXIS_DATA_DIR")
    if target.resolve() == source.resolve():
        raise BackupError("the backup file must not be the live database itself")
    if target.exists() and not overwrite:
        raise BackupError(f"{target} exists; choose another name or pass --force")
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(target.name + ".partial")
    partial.unlink(missing_ok=True)
    try:
        with closing(sqlite3.connect(source, timeout=LOCK_TIMEOUT_SECONDS)) as live:
            copy = sqlite3.connect(partial)
            try:
                _copy(live, copy)
                copy.execute("PRAGMA journal_mode=DELETE")  # one self-contained file
            finally:
                copy.close()
        check = check_database(partial)
        os.replace(partial, target)
    except sqlite3.DatabaseError as exc:
        raise BackupError(f"backing up {source} failed: {exc}") from exc
    finally:
        partial.unlink(missing_ok=True)
    return DatabaseCheck(target, check.revision, check.selections, check.model_versions)


def holders(path: Path) -> list[int]:
    """Ids of other processes that hold ``path`` (or its -wal/-shm) open (Linux /proc)."""
    names = {str(path), f"{path}-wal", f"{path}-shm"}
    found = []
    proc = Path("/proc")
    if not proc.is_dir():
        return []
    for entry in proc.iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            links = [os.readlink(fd) for fd in (entry / "fd").iterdir()]
        except OSError:  # gone, or not ours to read
            continue
        if names.intersection(links):
            found.append(int(entry.name))
    return sorted(found)


def restore_database(source: Path, target: Path) -> tuple[DatabaseCheck, Path | None]:
    """Replace ``target`` with the checked copy ``source``; the old one is kept as ``.bak``."""
    check_database(source)
    if source.resolve() == target.resolve():
        raise BackupError("the file to restore is the live database itself")
    pids = holders(target)
    if pids:
        raise BackupError(
            f"{target} is open in process {', '.join(map(str, pids))} (a running server?); "
            "stop it, then restore"
        )
    kept = None
    try:
        if target.exists():
            kept = target.with_name(target.name + ".bak")
            kept.unlink(missing_ok=True)
            with closing(sqlite3.connect(target, timeout=LOCK_TIMEOUT_SECONDS)) as old:
                keep = sqlite3.connect(kept)
                try:
                    _copy(old, keep)
                    keep.execute("PRAGMA journal_mode=DELETE")
                finally:
                    keep.close()
        target.parent.mkdir(parents=True, exist_ok=True)
        with closing(_connect_readonly(source)) as backup:
            live = sqlite3.connect(target, timeout=LOCK_TIMEOUT_SECONDS)
            try:
                _copy(backup, live)
            finally:
                live.close()
    except sqlite3.DatabaseError as exc:
        raise BackupError(f"restoring {target} failed: {exc}") from exc
    restored = check_database(target)
    return restored, kept
