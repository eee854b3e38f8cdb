"""Export every selection (merged with player, task, environment, description) and every human
description (the describe round) as JSON Lines or CSV, and import such a JSON Lines file: all
lines or none, duplicates (same client_id) skipped, so importing a file twice stores it once.

Each line has a ``kind``: ``selection`` (the default, so files from before human descriptions
were exported still import) or ``human_description``. A selection may answer a task that a human
description in the same file makes: the import stores the descriptions (and their tasks) first.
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

from annotation_db.description_queries import (
    existing_human_description_client_ids,
    human_description_export_rows,
)
from annotation_db.models import MAX_CLIENT_ID, OUTCOMES, Selection
from annotation_db.queries import (
    NewHumanDescription,
    NewSelection,
    add_human_description,
    add_selections,
    ensure_player,
    existing_client_ids,
    task_for_text,
)
from annotation_db.queries import export_rows as _export_rows
from annotation_db.session import transaction
from backend.identification.lexicon import Lexicon, StructuredDescription, load_lexicon
from backend.services.agreement import jaccard
from backend.services.assignment import sync_new_tasks
from backend.services.catalog import Catalog, TaskInfo
from backend.services.descriptions import DescriptionRejected, check_description, task_text
from backend.services.names import clean_display_name

SELECTION = "selection"
HUMAN_DESCRIPTION = "human_description"
KINDS = (SELECTION, HUMAN_DESCRIPTION)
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
#: The CSV's columns: a selection's, then a human description's own (empty on the other kind).
CSV_COLUMNS = ("kind", *EXPORT_COLUMNS, "description_id", "target", "symbols")
MAX_IMPORT_LINES = 200_000
#: The client ids POST /api/selections accepts (the import takes no others).
CLIENT_ID = re.compile(rf"[A-Za-z0-9_-]{{8,{MAX_CLIENT_ID}}}")


class ImportFormatError(ValueError):
    """An import file line is malformed; the message names the line and the field."""


def export_records(session: Session) -> list[dict[str, Any]]:
    """Every selection, then every human description, each with its ``kind`` first."""
    selections = [{"kind": SELECTION, **row} for row in _export_rows(session)]
    rows = human_description_export_rows(session)
    described = [{"kind": HUMAN_DESCRIPTION, **row} for row in rows]
    return selections + described


def export_jsonl(factory: sessionmaker[Session]) -> str:
    """Every selection and human description, one JSON object per line."""
    with factory() as session:
        records = export_records(session)
    return "".join(json.dumps(row, ensure_ascii=False) + "\n" for row in records)


def export_csv(factory: sessionmaker[Session]) -> str:
    """The same rows as CSV; ``selected`` and ``symbols`` are the words joined by spaces."""
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    with factory() as session:
        records = export_records(session)
    for row in records:
        words: dict[str, str] = {k: " ".join(row[k]) for k in ("selected", "symbols") if k in row}
        writer.writerow({**row, **words})
    return out.getvalue()


@dataclass(frozen=True)
class ImportResult:
    """How many lines were stored and how many were already there (every kind), and how many
    of them were human descriptions."""

    imported: int
    skipped_duplicates: int
    human_descriptions_imported: int = 0
    human_descriptions_skipped: int = 0


@dataclass(frozen=True)
class _SelectionLine:
    line: int
    record: dict[str, Any]
    environment_id: str
    description: str
    #: The task, or None for one a human description of the same file makes.
    task: TaskInfo | None


@dataclass(frozen=True)
class _DescriptionLine:
    line: int
    new: NewHumanDescription
    display_name: str


def _field(record: dict[str, Any], name: str, kind: type, line: int) -> Any:
    value = record.get(name)
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        raise ImportFormatError(f"line {line}: field {name!r} must be a {kind.__name__}")
    return value


def _record(text: str, line: int) -> dict[str, Any]:
    try:
        record = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ImportFormatError(f"line {line}: not valid JSON ({exc.msg})") from None
    if not isinstance(record, dict):
        raise ImportFormatError(f"line {line}: must be a JSON object as written by the export")
    kind = record.get("kind", SELECTION)
    if kind not in KINDS:
        raise ImportFormatError(f"line {line}: kind must be one of {', '.join(KINDS)}")
    return record


def _client_id(record: dict[str, Any], line: int) -> str:
    client_id: str = _field(record, "client_id", str, line)
    if not CLIENT_ID.fullmatch(client_id):
        raise ImportFormatError(
            f"line {line}: client_id must be 8-{MAX_CLIENT_ID} letters, digits, '-' or '_'"
        )
    return client_id


def _player_id(record: dict[str, Any], line: int) -> str:
    player_id: str = _field(record, "player_id", str, line)
    if not 1 <= len(player_id) <= 36:
        raise ImportFormatError(f"line {line}: player_id must be 1-36 characters")
    return player_id


def _parse_selection(
    record: dict[str, Any], line: int, catalog: Catalog, made: set[tuple[str, str]]
) -> _SelectionLine:
    """A selection line; its task exists, or a human description of the file makes it."""
    _client_id(record, line)
    env_id = _field(record, "environment_id", str, line)
    description = _field(record, "description", str, line)
    task = catalog.task_by_text(env_id, description)
    if task is None and (env_id, description) not in made:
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
    _player_id(record, line)
    return _SelectionLine(line, record, env_id, description, task)


def _task_text(
    record: dict[str, Any], words: list[str], lexicon: Lexicon, line: int
) -> tuple[StructuredDescription, str]:
    """The symbols parsed, and the task text: an exported one is kept if it has their words."""
    try:
        parsed = check_description(words, lexicon)
    except DescriptionRejected as exc:
        raise ImportFormatError(f"line {line}: symbols: {exc}") from None
    given = record.get("description")
    if given is None:
        return parsed, task_text(parsed, lexicon)
    try:
        same = isinstance(given, str) and lexicon.parse_description(given).key() == parsed.key()
    except ValueError:
        same = False
    if not same:
        raise ImportFormatError(
            f"line {line}: description {given!r} does not have the words of symbols {words!r}; "
            f"expected e.g. {task_text(parsed, lexicon)!r}"
        )
    return parsed, str(given)


def _parse_human_description(
    record: dict[str, Any], line: int, catalog: Catalog, lexicon: Lexicon
) -> _DescriptionLine:
    """A human description line: a target of a known environment, words the lexicon allows."""
    client_id = _client_id(record, line)
    env_id = _field(record, "environment_id", str, line)
    info = catalog.environments.get(env_id)
    if info is None:
        raise ImportFormatError(f"line {line}: no environment {env_id!r}")
    target = _field(record, "target", str, line)
    if target not in info.object_ids:
        raise ImportFormatError(
            f"line {line}: target {target!r} is not an object of {env_id} "
            f"({', '.join(info.object_ids)})"
        )
    words = _field(record, "symbols", list, line)
    parsed, text = _task_text(record, words, lexicon, line)
    new = NewHumanDescription(
        player_id=_player_id(record, line),
        environment_id=env_id,
        target=target,
        symbols=parsed.words,
        text=text,
        client_id=client_id,
        created_at=_created_at(record, line),
    )
    name = clean_display_name(str(record.get("display_name") or "")) or "imported"
    return _DescriptionLine(line, new, name)


def _created_at(record: dict[str, Any], line: int) -> datetime | None:
    value = record.get("created_at")
    if value is None:
        return None
    try:
        return datetime.fromisoformat(str(value))
    except ValueError:
        raise ImportFormatError(f"line {line}: created_at must be an ISO 8601 time") from None


def _parse_all(
    text: str, catalog: Catalog
) -> tuple[list[_DescriptionLine], list[_SelectionLine]]:
    """Every line validated (the first bad one raises), human descriptions first."""
    lines = [(n, t) for n, t in enumerate(text.splitlines(), start=1) if t.strip()]
    if len(lines) > MAX_IMPORT_LINES:
        raise ImportFormatError(f"at most {MAX_IMPORT_LINES} lines per import, got {len(lines)}")
    records = [(n, _record(t, n)) for n, t in lines]
    # The bundled lexicon, relations included: a description is data whichever model serves.
    lexicon = load_lexicon()
    described = [
        _parse_human_description(r, n, catalog, lexicon)
        for n, r in records
        if r.get("kind") == HUMAN_DESCRIPTION
    ]
    made = {(d.new.environment_id, d.new.text) for d in described}
    selections = [
        _parse_selection(r, n, catalog, made)
        for n, r in records
        if r.get("kind", SELECTION) == SELECTION
    ]
    return described, selections


def import_jsonl(factory: sessionmaker[Session], catalog: Catalog, text: str) -> ImportResult:
    """Validate every line, then store the new ones in one transaction (all or nothing); the
    tasks new human descriptions make are served at once."""
    described, selections = _parse_all(text, catalog)
    with transaction(factory) as session:
        new_descriptions = _store_descriptions(session, described)
        seen = existing_client_ids(session, [s.record["client_id"] for s in selections])
        imported = 0
        for s in selections:
            if s.record["client_id"] in seen:
                continue
            _store_imported(session, s)
            seen.add(s.record["client_id"])
            imported += 1
    if new_descriptions:
        with factory() as session:
            sync_new_tasks(session, catalog)
    stored = imported + new_descriptions
    return ImportResult(
        imported=stored,
        skipped_duplicates=len(selections) + len(described) - stored,
        human_descriptions_imported=new_descriptions,
        human_descriptions_skipped=len(described) - new_descriptions,
    )


def _store_descriptions(session: Session, described: list[_DescriptionLine]) -> int:
    """Append the human descriptions not stored yet (and their tasks); returns how many."""
    seen = existing_human_description_client_ids(session, [d.new.client_id for d in described])
    added = 0
    for d in described:
        if d.new.client_id in seen:
            continue
        ensure_player(session, d.new.player_id, d.display_name, synthetic=False)
        add_human_description(session, d.new)
        seen.add(d.new.client_id)
        added += 1
    return added


def _store_imported(session: Session, s: _SelectionLine) -> None:
    record, line = s.record, s.line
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
    task, gold = s.task, None
    if task is not None:
        task_id = task.id
    else:  # a task a human description of this file made, just now
        task_id = task_for_text(session, s.environment_id, s.description).id
    if task is not None and task.is_gold and task.gold_answer and record["outcome"] == "selected":
        gold = jaccard(frozenset(record["selected"]), frozenset(task.gold_answer))
    add_selections(
        session,
        [
            NewSelection(
                player_id=player.id,
                task_id=task_id,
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
