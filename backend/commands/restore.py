"""``deixis restore IN.db``: bring back a backup (checked first; the old database kept as .bak)."""

from __future__ import annotations

import argparse
from pathlib import Path

from backend.cli import CommandError
from backend.settings import get_settings

NAME = "restore"
HELP = "replace the SQLite database with a checked backup (stop the server first)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``deixis restore``."""
    parser.add_argument("backup", metavar="IN.db", help="a file written by 'deixis backup'")


def run(args: argparse.Namespace) -> int:
    """Check IN.db (integrity, schema revision), keep the current database as .bak, restore."""
    from annotation_db.backup import BackupError, restore_database, sqlite_path

    try:
        target = sqlite_path(get_settings().resolved_database_url)
        check, kept = restore_database(Path(args.backup), target)
    except BackupError as exc:
        raise CommandError(str(exc)) from exc
    where = f"; the previous database is kept as {kept}" if kept else ""
    print(
        f"restored {target} from {args.backup}: integrity ok, schema {check.revision}, "
        f"{check.selections} selections, {check.model_versions} model versions{where}"
    )
    return 0
