"""Export every selection (merged with player, task, environment, description) as JSON Lines or
CSV, and import such a JSON Lines file: all lines or none, duplicates (same client_id) skipped.
"""

from __future__ import annotations

import csv
import io
import json
import re
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.models import MAX_CLIENT_ID, OUTCOMES, Selection
from annotation_db.queries import NewSelection, add_selections, ensure_player, existing_client_ids
from annotation_db.queries import export_rows as _export_rows
from annotation_db.session import transaction
from backend.services.agreement import jaccard
from backend.services.catalog import Catalog, TaskInfo
from backend.services.names import clean_display_name

EXPORT_COLUMNS = (
    "selection_id",
    "client_id",
    "player_id",
    "display_name",
    "synthetic",
    "task_id",
    "environment_id",
    "description",
    "outcome",
    "selected",
    "gold_agreement",
    "supersedes_client_id",
    "created_at",
)
MAX_IMPORT_LINES = 200_000
#: The client ids POST /api/selections accepts (the import takes no others).
CLIENT_ID = re.compile(rf"[A-Za-z0-9_-]{{8,{MAX_CLIENT_ID}}}")


class ImportFormatError(ValueError):
    """An import file line is malformed; the message names the line and the field."""


def export_jsonl(factory: sessionmaker[Session]) -> str:
    """Every selection, one JSON object per line."""
    with factory() as session:
        return "".join(json.dumps(row, ensure_ascii=False) + "\n" for row in _export_rows(session))


def export_csv(factory: sessionmaker[Session]) -> str:
    """Every selection as CSV; ``selected`` is the ids joined by spaces."""
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=EXPORT_COLUMNS, lineterminator="\n")
    writer.writeheader()
    with factory() as session:
        for row in _export_rows(session):
            writer.writerow({**row, "selected": " ".join(row["selected"])})
    return out.getvalue()


@dataclass(frozen=True)
class ImportResult:
    """How many lines were stored and how many were already there."""

    imported: int
    skipped_duplicates: int


def _field(record: dict[str, Any], name: str, kind: type, line: int) -> Any:
    value = record.get(name)
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        raise ImportFormatError(f"line {line}: field {name!r} must be a {kind.__name__}")
    return value


def _parse_line(text: str, line: int, catalog: Catalog) -> tuple[dict[str, Any], TaskInfo]:
    try:
        record = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ImportFormatError(f"line {line}: not valid JSON ({exc.msg})") from None
    if not isinstance(record, dict):
        raise ImportFormatError(f"line {line}: must be a JSON object as written by the export")
    client_id = _field(record, "client_id", str, line)
    if not CLIENT_ID.fullmatch(client_id):
        raise ImportFormatError(
            f"line {line}: client_id must be 8-{MAX_CLIENT_ID} letters, digits, '-' or '_'"
        )
    env_id = _field(record, "environment_id", str, line)
    description = _field(record, "description", str, line)
    task = catalog.task_by_text(env_id, description)
    if task is None:
        raise ImportFormatError(f"line {line}: no task {description!r} in environment {env_id!r}")
    outcome = _field(record, "outcome", str, line)
    if outcome not in OUTCOMES:
        raise ImportFormatError(f"line {line}: outcome must be one of {', '.join(OUTCOMES)}")
    selected = _field(record, "selected", list, line)
    objects = set(catalog.environments[env_id].object_ids)
    if any(not isinstance(s, str) or s not in objects for s in selected):
        raise ImportFormatError(f"line {line}: selected must name objects of {env_id}")
    if bool(selected) != (outcome == "selected"):
        raise ImportFormatError(f"line {line}: selected must be non-empty exactly for 'selected'")
    player_id = _field(record, "player_id", str, line)
    if not 1 <= len(player_id) <= 36:
        raise ImportFormatError(f"line {line}: player_id must be 1-36 characters")
    return record, task


def _created_at(record: dict[str, Any], line: int) -> datetime | None:
    value = record.get("created_at")
    if value is None:
        return None
    try:
        return datetime.fromisoformat(str(value))
    except ValueError:
        raise ImportFormatError(f"line {line}: created_at must be an ISO 8601 time") from None


def import_jsonl(factory: sessionmaker[Session], catalog: Catalog, text: str) -> ImportResult:
    """Validate every line, then store the new ones in one transaction (all or nothing)."""
    lines = [(n, t) for n, t in enumerate(text.splitlines(), start=1) if t.strip()]
    if len(lines) > MAX_IMPORT_LINES:
        raise ImportFormatError(f"at most {MAX_IMPORT_LINES} lines per import, got {len(lines)}")
    parsed = [(n, *_parse_line(t, n, catalog)) for n, t in lines]
    with transaction(factory) as session:
        seen = existing_client_ids(session, [r["client_id"] for _, r, _ in parsed])
        imported = 0
        for n, record, task in parsed:
            if record["client_id"] in seen:
                continue
            _store_imported(session, n, record, task)
            seen.add(record["client_id"])
            imported += 1
    return ImportResult(imported, len(parsed) - imported)


def _store_imported(session: Session, line: int, record: dict[str, Any], task: TaskInfo) -> None:
    synthetic = bool(record.get("synthetic", False))
    name = clean_display_name(str(record.get("display_name") or "")) or "imported"
    player = ensure_player(session, record["player_id"], name, synthetic)
    supersedes = record.get("supersedes_client_id")
    supersedes_id = None
    if supersedes is not None:
        query = select(Selection.id).where(Selection.client_id == supersedes)
        supersedes_id = session.scalar(query)
        if supersedes_id is None:
            raise ImportFormatError(f"line {line}: supersedes unknown client_id {supersedes!r}")
    gold = None
    if task.is_gold and task.gold_answer and record["outcome"] == "selected":
        gold = jaccard(frozenset(record["selected"]), frozenset(task.gold_answer))
    add_selections(
        session,
        [
            NewSelection(
                player_id=player.id,
                task_id=task.id,
                outcome=record["outcome"],
                selected=tuple(record["selected"]),
                client_id=record["client_id"],
                synthetic=synthetic,
                gold_agreement=gold,
                supersedes_id=supersedes_id,
                created_at=_created_at(record, line),
            )
        ],
    )
