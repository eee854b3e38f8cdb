"""Export and import of human descriptions (the describe round) with the selections: a round
trip into a fresh store, idempotent, validated line by line, all or nothing."""

from __future__ import annotations

import csv
import io
import json
import shutil
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import func, select

from annotation_db.models import HumanDescription, Player, Selection, Task
from annotation_db.queries import (
    NewHumanDescription,
    NewSelection,
    append_human_description,
    append_selection,
    create_player,
)
from annotation_db.session import transaction
from backend.identification.lexicon import load_lexicon
from backend.services.bootstrap import Services, start_services
from backend.services.descriptions import check_description, task_text
from backend.services.exchange import (
    CSV_COLUMNS,
    ImportFormatError,
    export_csv,
    export_jsonl,
    import_jsonl,
)
from backend.settings import Settings

WRITTEN = (["red", "next_to", "blue"], ["big", "green"], ["on", "white", "left"])


@pytest.fixture
def fresh(seeded_store: Path, tmp_path: Path) -> Iterator[Services]:
    """A second store, seeded like the first and without any human data."""
    target = tmp_path / "fresh"
    shutil.copytree(seeded_store, target)
    settings = Settings(data_dir=target, seed_source="fixture", admin_token="t" * 20)
    running = start_services(settings, say=lambda _m: None)
    yield running
    running.close()


def write_descriptions(services: Services) -> list[tuple[int, int]]:
    """A player writes three descriptions (one relational, one on a landmark); another player
    identifies each; returns (description id, task id) pairs."""
    lexicon = load_lexicon()
    with transaction(services.factory) as session:
        create_player(session, "author-1", "Ada", token=None)
        create_player(session, "reader-1", "Bo", token=None)
    env = next(iter(services.catalog.environments.values()))
    made = []
    for n, words in enumerate(WRITTEN):
        parsed = check_description(words, lexicon)
        new = NewHumanDescription("author-1", env.id, env.object_ids[n % env.environment.n_objects],
                                  parsed.words, task_text(parsed, lexicon), f"described-{n:04d}")
        row, task, _ = append_human_description(services.factory, new)
        append_selection(services.factory, NewSelection(
            "reader-1", task.id, "selected", (env.object_ids[0],), f"identified-{n:04d}"))
        made.append((row.id, task.id))
    return made


def human_rows(services: Services) -> list[tuple[Any, ...]]:
    with services.factory() as session:
        query = select(HumanDescription, Task).join(Task, Task.id == HumanDescription.task_id)
        return sorted(
            (h.client_id, h.player_id, h.environment_id, h.target, tuple(h.symbols),
             t.description.text, h.created_at.isoformat())
            for h, t in session.execute(query)
        )


def counts(services: Services) -> tuple[int, int, int, int]:
    with services.factory() as session:
        return tuple(  # type: ignore[return-value]
            session.scalar(select(func.count()).select_from(table)) or 0
            for table in (HumanDescription, Selection, Task, Player)
        )


def test_export_lists_human_descriptions_after_the_selections(services: Services) -> None:
    write_descriptions(services)
    lines = [json.loads(line) for line in export_jsonl(services.factory).splitlines()]
    kinds = [line["kind"] for line in lines]
    assert kinds == sorted(kinds, key=lambda k: k != "selection")
    described = [line for line in lines if line["kind"] == "human_description"]
    assert [d["symbols"] for d in described] == [list(w) for w in WRITTEN]
    assert [d["description"] for d in described] == [
        "red next_to blue", "big green", "on left white"
    ]
    assert {d["display_name"] for d in described} == {"Ada"}
    rows = list(csv.DictReader(io.StringIO(export_csv(services.factory))))
    assert tuple(rows[0]) == CSV_COLUMNS
    csv_described = [r for r in rows if r["kind"] == "human_description"]
    assert [r["symbols"] for r in csv_described] == [" ".join(w) for w in WRITTEN]
    assert len(rows) == len(lines)


def test_round_trip_into_a_fresh_store_then_again_stores_nothing(
    services: Services, fresh: Services
) -> None:
    write_descriptions(services)
    exported = export_jsonl(services.factory)
    n_lines = len(exported.splitlines())
    result = import_jsonl(fresh.factory, fresh.catalog, exported)
    assert (result.human_descriptions_imported, result.human_descriptions_skipped) == (3, 0)
    # The seed's synthetic selections are in both stores: only the readers' answers are new.
    assert (result.imported, result.skipped_duplicates) == (6, n_lines - 6)
    assert human_rows(fresh) == human_rows(services)
    # The new tasks are served at once, and the readers' answers are on them.
    texts = {fresh.catalog.tasks[t].description for t in fresh.catalog.tasks}
    assert {"red next_to blue", "big green", "on left white"} <= texts
    with fresh.factory() as session:
        answered = session.execute(
            select(Selection.client_id, Task.id).join(Task, Task.id == Selection.task_id)
            .where(Selection.player_id == "reader-1")
        ).all()
        by_task = {h.task_id for h in session.scalars(select(HumanDescription))}
    assert {task for _, task in answered} == by_task

    before = counts(fresh)
    again = import_jsonl(fresh.factory, fresh.catalog, exported)
    assert (again.imported, again.skipped_duplicates) == (0, n_lines)
    assert again.human_descriptions_skipped == 3
    assert counts(fresh) == before


def human_line(services: Services, **changes: Any) -> dict[str, Any]:
    env = next(iter(services.catalog.environments.values()))
    line = {"kind": "human_description", "client_id": uuid.uuid4().hex, "player_id": "p-new",
            "display_name": "New", "environment_id": env.id, "target": env.object_ids[0],
            "symbols": ["red", "next_to", "blue"], "description": "red next_to blue"}
    return line | changes


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"symbols": ["red", "next_to"], "description": None},
         "the relation 'next_to' needs landmark words after it"),
        ({"symbols": ["red", "on", "blue", "left_of", "green"], "description": None},
         "has 2 relations"),
        ({"symbols": ["purple"], "description": None}, "'purple' are not in the lexicon"),
        ({"description": "blue next_to red"}, "does not have the words of symbols"),
        ({"target": "zz"}, "target 'zz' is not an object of"),
        ({"environment_id": "nowhere"}, "no environment 'nowhere'"),
        ({"client_id": "short"}, "client_id must be"),
        ({"kind": "vote"}, "kind must be one of selection, human_description"),
    ],
)
def test_a_bad_human_description_line_stores_nothing(
    services: Services, changes: dict[str, Any], message: str
) -> None:
    good = human_line(services)
    bad = {k: v for k, v in human_line(services, **changes).items() if v is not None}
    # A selection on the good line's new task: refused with the rest, as the whole file is.
    answer = {"kind": "selection", "client_id": uuid.uuid4().hex, "player_id": "p-new",
              "environment_id": good["environment_id"], "description": "red next_to blue",
              "outcome": "selected", "selected": [good["target"]]}
    before = counts(services)
    body = "\n".join(json.dumps(x) for x in (good, answer, bad)) + "\n"
    with pytest.raises(ImportFormatError) as refused:
        import_jsonl(services.factory, services.catalog, body)
    assert str(refused.value).startswith("line 3:")
    assert message in str(refused.value)
    assert counts(services) == before

    ok = import_jsonl(services.factory, services.catalog, "\n".join(
        json.dumps(x) for x in (answer, good)))  # the order of the lines does not matter
    assert (ok.imported, ok.human_descriptions_imported) == (2, 1)
    assert any(t.description == "red next_to blue" for t in services.catalog.tasks.values())


def test_a_selection_on_a_task_nobody_made_is_refused(services: Services) -> None:
    env = next(iter(services.catalog.environments.values()))
    answer = {"client_id": uuid.uuid4().hex, "player_id": "p-new", "environment_id": env.id,
              "description": "red next_to blue", "outcome": "selected",
              "selected": [env.object_ids[0]]}
    with pytest.raises(ImportFormatError, match="line 1: no task 'red next_to blue'"):
        import_jsonl(services.factory, services.catalog, json.dumps(answer))
