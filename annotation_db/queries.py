"""Queries of the store. Every write is append-only; exactly-once rests on UNIQUE(client_id)."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import Integer, func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.models import (
    Description,
    EnvironmentRow,
    HumanDescription,
    ModelVersion,
    Player,
    RetrainJob,
    Selection,
    Task,
    utcnow,
)


def hash_token(token: str) -> str:
    """The stored form of a player token (sha256 hex; tokens are 256-bit random)."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


# ----------------------------------------------------------------------------- players


def create_player(
    session: Session, player_id: str, display_name: str, token: str | None, synthetic: bool = False
) -> Player:
    """Add a player; only the token's hash is stored."""
    player = Player(
        id=player_id,
        display_name=display_name,
        token_hash=hash_token(token) if token is not None else None,
        synthetic=synthetic,
    )
    session.add(player)
    session.flush()
    return player


def player_by_token(session: Session, token: str) -> Player | None:
    """The player holding ``token``, if any."""
    return session.scalar(select(Player).where(Player.token_hash == hash_token(token)))


def ensure_player(session: Session, player_id: str, display_name: str, synthetic: bool) -> Player:
    """The player ``player_id``, created without a token if missing (simulated or imported)."""
    player = session.get(Player, player_id)
    if player is None:
        player = create_player(session, player_id, display_name, None, synthetic)
    return player


# ----------------------------------------------------------------------------- catalogue


def environment_count(session: Session) -> int:
    """Number of stored environments (0 means the store still needs seeding)."""
    return session.scalar(select(func.count()).select_from(EnvironmentRow)) or 0


def all_environments(session: Session) -> Sequence[EnvironmentRow]:
    """Every environment, by id."""
    return session.scalars(select(EnvironmentRow).order_by(EnvironmentRow.id)).all()


def environment_image(session: Session, environment_id: str) -> bytes | None:
    """The PNG of one environment, if it exists."""
    return session.scalar(
        select(EnvironmentRow.image_png).where(EnvironmentRow.id == environment_id)
    )


def all_tasks(session: Session) -> Sequence[Task]:
    """Every task with its environment and description loaded."""
    return session.scalars(select(Task).order_by(Task.id)).unique().all()


def get_or_create_description(session: Session, text: str) -> Description:
    """The description with normalised ``text``, added if new."""
    description = session.scalar(select(Description).where(Description.text == text))
    if description is None:
        description = Description(text=text)
        session.add(description)
        session.flush()
    return description


# ----------------------------------------------------------------------------- selections


@dataclass(frozen=True)
class NewSelection:
    """A selection to append (validated by the caller against the task's objects)."""

    player_id: str
    task_id: int
    outcome: str
    selected: tuple[str, ...]
    client_id: str
    synthetic: bool = False
    gold_agreement: float | None = None
    supersedes_id: int | None = None
    created_at: datetime | None = None


def selection_by_client_id(session: Session, client_id: str) -> Selection | None:
    """The selection stored under ``client_id``, if any."""
    return session.scalar(select(Selection).where(Selection.client_id == client_id))


def _selection_row(new: NewSelection) -> Selection:
    return Selection(
        player_id=new.player_id,
        task_id=new.task_id,
        outcome=new.outcome,
        selected=list(new.selected),
        client_id=new.client_id,
        synthetic=new.synthetic,
        gold_agreement=new.gold_agreement,
        supersedes_id=new.supersedes_id,
        created_at=new.created_at or utcnow(),
    )


def append_selection(factory: sessionmaker[Session], new: NewSelection) -> tuple[Selection, bool]:
    """Store ``new`` exactly once: returns (row, duplicate); a repeated client_id stores nothing.

    The database's UNIQUE(client_id) decides, so this holds across threads and processes.
    """
    with factory() as session:
        try:
            with session.begin():
                row = _selection_row(new)
                session.add(row)
            return row, False
        except IntegrityError:
            session.rollback()
            existing = selection_by_client_id(session, new.client_id)
            if existing is None:  # the integrity error was something else: re-raise it
                raise
            return existing, True


def add_selections(session: Session, rows: Iterable[NewSelection]) -> int:
    """Bulk-append selections inside the caller's transaction (seeding); returns the count."""
    objects = [_selection_row(r) for r in rows]
    session.add_all(objects)
    session.flush()
    return len(objects)


def existing_client_ids(session: Session, client_ids: Sequence[str]) -> set[str]:
    """Which of ``client_ids`` are already stored."""
    found: set[str] = set()
    for start in range(0, len(client_ids), 500):
        chunk = list(client_ids[start : start + 500])
        found.update(
            session.scalars(select(Selection.client_id).where(Selection.client_id.in_(chunk)))
        )
    return found


def player_task_ids(session: Session, player_id: str) -> set[int]:
    """The tasks ``player_id`` has answered in any way (selected, none or skip)."""
    return set(session.scalars(select(Selection.task_id).where(Selection.player_id == player_id)))


def player_done_count(session: Session, player_id: str) -> int:
    """How many distinct tasks ``player_id`` has answered."""
    return (
        session.scalar(
            select(func.count(func.distinct(Selection.task_id))).where(
                Selection.player_id == player_id
            )
        )
        or 0
    )


def human_counts_per_task(session: Session) -> dict[int, int]:
    """Number of human (non-synthetic, non-skip) answers per task."""
    rows = session.execute(
        select(Selection.task_id, func.count())
        .where(Selection.synthetic.is_(False), Selection.outcome != "skip")
        .group_by(Selection.task_id)
    )
    return {task_id: count for task_id, count in rows}


def current_selections(
    session: Session, synthetic: bool | None = None, outcome: str | None = "selected"
) -> list[Selection]:
    """Selections not superseded by a later one, optionally filtered by source and outcome."""
    superseded = select(Selection.supersedes_id).where(Selection.supersedes_id.is_not(None))
    query = select(Selection).where(Selection.id.not_in(superseded))
    if synthetic is not None:
        query = query.where(Selection.synthetic.is_(synthetic))
    if outcome is not None:
        query = query.where(Selection.outcome == outcome)
    return list(session.scalars(query.order_by(Selection.id)))


def count_selections(session: Session, synthetic: bool | None = None) -> int:
    """Number of stored selections (of one source, or all)."""
    query = select(func.count()).select_from(Selection)
    if synthetic is not None:
        query = query.where(Selection.synthetic.is_(synthetic))
    return session.scalar(query) or 0


def export_rows(session: Session) -> list[dict[str, Any]]:
    """Every selection merged with its player, task, environment and description (export)."""
    superseded = Selection.__table__.alias("superseded")
    query = (
        select(
            Selection,
            Player.display_name,
            Task.environment_id,
            Description.text,
            superseded.c.client_id,
        )
        .join(Player, Player.id == Selection.player_id)
        .join(Task, Task.id == Selection.task_id)
        .join(Description, Description.id == Task.description_id)
        .outerjoin(superseded, superseded.c.id == Selection.supersedes_id)
        .order_by(Selection.id)
    )
    return [
        {
            "selection_id": s.id,
            "client_id": s.client_id,
            "player_id": s.player_id,
            "display_name": name,
            "synthetic": s.synthetic,
            "task_id": s.task_id,
            "environment_id": env_id,
            "description": text,
            "outcome": s.outcome,
            "selected": list(s.selected),
            "gold_agreement": s.gold_agreement,
            "supersedes_client_id": old_client_id,
            "created_at": s.created_at.isoformat(),
        }
        for s, name, env_id, text, old_client_id in session.execute(query)
    ]


def gold_accuracy_per_player(session: Session) -> list[dict[str, Any]]:
    """Per player: gold tasks answered and the mean agreement with the gold answers."""
    rows = session.execute(
        select(
            Player.id,
            Player.display_name,
            Player.synthetic,
            func.count(Selection.id),
            func.avg(Selection.gold_agreement),
        )
        .join(Selection, Selection.player_id == Player.id)
        .where(Selection.gold_agreement.is_not(None))
        .group_by(Player.id, Player.display_name, Player.synthetic)
        .order_by(Player.id)
    )
    return [
        {
            "player_id": pid,
            "display_name": name,
            "synthetic": bool(synth),
            "gold_answered": int(n),
            "gold_accuracy": float(mean),
        }
        for pid, name, synth, n, mean in rows
    ]


# ----------------------------------------------------------------------------- models and jobs


def active_model_version(session: Session) -> ModelVersion | None:
    """The active model version (the newest if, after a crash, several claim to be)."""
    return session.scalar(
        select(ModelVersion).where(ModelVersion.active.is_(True)).order_by(ModelVersion.id.desc())
    )


def active_version_name(session: Session) -> str | None:
    """The name of :func:`active_model_version`, read without its parameters (cheap to poll)."""
    return session.scalar(
        select(ModelVersion.version)
        .where(ModelVersion.active.is_(True))
        .order_by(ModelVersion.id.desc())
        .limit(1)
    )


def all_model_versions(session: Session) -> Sequence[ModelVersion]:
    """Every model version, newest first."""
    return session.scalars(select(ModelVersion).order_by(ModelVersion.id.desc())).all()


def activate_model_version(session: Session, version_id: int) -> None:
    """Make ``version_id`` the only active version (one transaction: all or nothing)."""
    session.execute(update(ModelVersion).where(ModelVersion.id != version_id).values(active=False))
    session.execute(update(ModelVersion).where(ModelVersion.id == version_id).values(active=True))


def update_job(session: Session, job_id: int, **values: Any) -> None:
    """Set fields of a retrain job and its update time."""
    session.execute(
        update(RetrainJob).where(RetrainJob.id == job_id).values(updated_at=utcnow(), **values)
    )


def description_counts(session: Session) -> list[dict[str, Any]]:
    """Per task: its environment, description and number of human and synthetic answers."""
    human = func.sum(
        func.cast((Selection.synthetic.is_(False)) & (Selection.outcome != "skip"), Integer)
    )
    synthetic = func.sum(func.cast(Selection.synthetic.is_(True), Integer))
    skips = func.sum(func.cast(Selection.outcome == "skip", Integer))
    rows = session.execute(
        select(Task.id, Task.environment_id, Description.text, human, synthetic, skips)
        .join(Description, Description.id == Task.description_id)
        .outerjoin(Selection, Selection.task_id == Task.id)
        .group_by(Task.id, Task.environment_id, Description.text)
        .order_by(Task.id)
    )
    return [
        {
            "task_id": tid,
            "environment_id": env,
            "description": text,
            "human": int(h or 0),
            "synthetic": int(s or 0),
            "skips": int(k or 0),
        }
        for tid, env, text, h, s, k in rows
    ]


# ----------------------------------------------------------------------------- human descriptions


@dataclass(frozen=True)
class NewHumanDescription:
    """A description a player wrote (validated by the caller against lexicon and objects)."""

    player_id: str
    environment_id: str
    target: str
    symbols: tuple[str, ...]
    #: The task's normalised description text (the symbols in lexicon order).
    text: str
    client_id: str
    #: When it was written; None for now (an import keeps the exported time).
    created_at: datetime | None = None


def human_description_by_client_id(session: Session, client_id: str) -> HumanDescription | None:
    """The human description stored under ``client_id``, if any."""
    return session.scalar(select(HumanDescription).where(HumanDescription.client_id == client_id))


def task_for_text(session: Session, environment_id: str, text: str) -> Task:
    """The task of ``text`` in the environment, added (not gold) if new, in this transaction."""
    description = get_or_create_description(session, text)
    task = session.scalar(
        select(Task).where(
            Task.environment_id == environment_id, Task.description_id == description.id
        )
    )
    if task is None:
        task = Task(environment_id=environment_id, description_id=description.id, is_gold=False)
        session.add(task)
        session.flush()
    return task


def add_human_description(session: Session, new: NewHumanDescription) -> HumanDescription:
    """Append ``new`` and, if needed, its task inside the caller's transaction."""
    task = task_for_text(session, new.environment_id, new.text)
    row = HumanDescription(
        player_id=new.player_id,
        environment_id=new.environment_id,
        target=new.target,
        symbols=list(new.symbols),
        task_id=task.id,
        client_id=new.client_id,
        created_at=new.created_at or utcnow(),
    )
    session.add(row)
    session.flush()
    return row


def append_human_description(
    factory: sessionmaker[Session], new: NewHumanDescription
) -> tuple[HumanDescription, Task, bool]:
    """Store ``new`` and its task in one transaction, exactly once: (row, task, duplicate).

    A repeated client_id stores nothing and returns the first row; a task another process
    created meanwhile (UNIQUE(environment, description)) is retried once and reused.
    """
    for attempt in range(2):
        with factory() as session:
            try:
                with session.begin():
                    row = add_human_description(session, new)
                    task = session.get(Task, row.task_id)
                    assert task is not None  # just stored or found
                session.expunge_all()
                return row, task, False
            except IntegrityError:
                session.rollback()
                existing = human_description_by_client_id(session, new.client_id)
                if existing is not None:
                    stored_task = session.get(Task, existing.task_id)
                    assert stored_task is not None  # a foreign key
                    session.expunge_all()
                    return existing, stored_task, True
                if attempt == 1:
                    raise
    raise AssertionError("unreachable")


def authored_task_ids(session: Session, player_id: str) -> set[int]:
    """The tasks made from descriptions ``player_id`` wrote (never assigned back to them)."""
    return set(
        session.scalars(
            select(HumanDescription.task_id).where(HumanDescription.player_id == player_id)
        )
    )


def human_description_counts(session: Session) -> dict[tuple[str, str], int]:
    """Number of human descriptions per (environment, target object)."""
    rows = session.execute(
        select(HumanDescription.environment_id, HumanDescription.target, func.count()).group_by(
            HumanDescription.environment_id, HumanDescription.target
        )
    )
    return {(env, target): count for env, target, count in rows}


def all_human_descriptions(session: Session) -> Sequence[HumanDescription]:
    """Every human description, oldest first."""
    return session.scalars(select(HumanDescription).order_by(HumanDescription.id)).all()


def tasks_after(session: Session, task_id: int) -> list[tuple[int, str, str, bool, Any]]:
    """Tasks with an id above ``task_id`` as (id, environment, description text, gold flag,
    gold answer), without loading their environments (tasks other processes added)."""
    rows = session.execute(
        select(Task.id, Task.environment_id, Description.text, Task.is_gold, Task.gold_answer)
        .join(Description, Description.id == Task.description_id)
        .where(Task.id > task_id)
        .order_by(Task.id)
    )
    return [tuple(row) for row in rows]  # type: ignore[misc]
