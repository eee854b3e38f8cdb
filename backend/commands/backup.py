"""``deixis backup OUT.db``: a consistent copy of the SQLite store, safe while the server runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from backend.cli import CommandError
from backend.settings import get_settings

NAME = "backup"
HELP = "write a consistent copy of the SQLite database (online backup; the server may run)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``deixis backup``."""
    parser.add_argument("out", metavar="OUT.db", help="file to write the copy to")
    parser.add_argument("--force", action="store_true", help="overwrite OUT.db if it exists")


def run(args: argparse.Namespace) -> int:
    """Copy the database of the current settings to OUT.db and check the copy."""
    from annotation_db.backup import BackupError, backup_database, sqlite_path

    try:
        source = sqlite_path(get_settings().resolved_database_url)
        check = backup_database(source, Path(args.out), overwrite=args.force)
    except BackupError as exc:
        raise CommandError(str(exc)) from exc
    print(
        f"backed up {source} to {check.path}: integrity ok, schema {check.revision}, "
        f"{check.selections} selections, {check.model_versions} model versions"
    )
    return 0
