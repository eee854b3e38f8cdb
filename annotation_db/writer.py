"""Group commit for selections: one writer thread stores queued submits in shared transactions.

Each submit is still its own row, acknowledged only after the transaction holding it commits,
and exactly-once still rests on UNIQUE(client_id). A batch is one ``INSERT ... ON CONFLICT
(client_id) DO NOTHING RETURNING`` (SQLite and PostgreSQL): the rows it returns are new, the
client ids it skipped were stored before (by this process or another) and are looked up. Any
other integrity error (a task that does not exist) rolls the batch back and it is retried row
by row, so one bad submit fails alone. Results reach an event loop once per batch, not once
per submit.
"""

from __future__ import annotations

import asyncio
import logging
import queue
import threading
from collections import defaultdict
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, Engine, Executable, Table, func, insert, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.models import Selection, utcnow
from annotation_db.queries import NewSelection, append_selection
from annotation_db.session import writer_turn

log = logging.getLogger(__name__)
MAX_BATCH = 256
_TABLE: Table = Selection.__table__  # type: ignore[assignment]


@dataclass(frozen=True)
class Stored:
    """The outcome of one submit: the row that holds it and the player's count of done tasks."""

    selection_id: int
    duplicate: bool
    player_id: str
    task_id: int
    player_done: int


Outcome = Stored | BaseException


@dataclass(frozen=True)
class _LoopWaiter:
    """An asyncio future waiting in ``loop`` for one submit."""

    loop: asyncio.AbstractEventLoop
    future: asyncio.Future[Stored]


_Waiter = Future[Stored] | _LoopWaiter
_Item = tuple[NewSelection, _Waiter]


class SelectionWriter:
    """Queues selections and commits them in batches on a daemon thread."""

    def __init__(self, factory: sessionmaker[Session]) -> None:
        self._factory = factory
        bind = factory.kw.get("bind")
        if not isinstance(bind, Engine):
            raise TypeError("the selection writer needs a session factory bound to an engine")
        self._engine: Engine = bind
        self._insert = _insert_skipping_stored(bind.dialect.name)
        self._queue: queue.Queue[_Item | None] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="selection-writer", daemon=True)
        self._thread.start()

    def submit(self, new: NewSelection) -> Future[Stored]:
        """Queue ``new``; the future resolves once it is committed (or found to be a repeat)."""
        future: Future[Stored] = Future()
        self._queue.put((new, future))
        return future

    async def store(self, new: NewSelection) -> Stored:
        """Queue ``new`` and wait (without blocking the event loop) until it is committed."""
        loop = asyncio.get_running_loop()
        future: asyncio.Future[Stored] = loop.create_future()
        self._queue.put((new, _LoopWaiter(loop, future)))
        return await future

    def close(self) -> None:
        """Store what is queued, then stop the thread."""
        self._queue.put(None)
        self._thread.join(timeout=30)

    def _run(self) -> None:
        while True:
            first = self._queue.get()
            if first is None:
                return
            batch = [first]
            stop = False
            while len(batch) < MAX_BATCH:
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
                if item is None:
                    stop = True
                    break
                batch.append(item)
            _deliver([waiter for _, waiter in batch], self._outcomes([new for new, _ in batch]))
            if stop:
                return

    def _outcomes(self, batch: list[NewSelection]) -> list[Outcome]:
        """One result (or the exception that stopped it) per submit of ``batch``."""
        try:
            return list(self._store_batch(batch))
        except IntegrityError:  # not a repeat (those are skipped): settle row by row
            return [self._store_one(new) for new in batch]
        except Exception as exc:  # database down, disk full: every submit of the batch fails
            log.exception("storing %d selections failed", len(batch))
            return [exc] * len(batch)

    def _store_one(self, new: NewSelection) -> Outcome:
        try:
            row, duplicate = append_selection(self._factory, new)
            with self._engine.connect() as connection:
                done = _done_counts(connection, {row.player_id})[row.player_id]
            return Stored(row.id, duplicate, row.player_id, row.task_id, done)
        except Exception as exc:
            return exc

    def _store_batch(self, batch: list[NewSelection]) -> list[Stored]:
        fresh: dict[str, NewSelection] = {}
        for new in batch:
            fresh.setdefault(new.client_id, new)
        with writer_turn(self._factory), self._engine.begin() as connection:
            # In client-id order, so two writers inserting the same ids lock them alike
            # (PostgreSQL) and cannot deadlock.
            owners = self._insert(connection, sorted(fresh.values(), key=_client_id))
            inserted = set(owners)
            stored_before = set(fresh) - inserted
            if stored_before:
                owners.update(_existing_rows(connection, stored_before))
            done = _done_counts(connection, {player for _, player, _ in owners.values()})
        return _settle(batch, inserted, owners, done)


_Row = tuple[int, str, int]  # selection id, player id, task id
_Insert = Callable[[Connection, list[NewSelection]], dict[str, _Row]]


def _insert_skipping_stored(dialect: str) -> _Insert:
    """Insert rows, skipping client ids already stored; the inserted rows by client id."""
    statement = _on_conflict_do_nothing(dialect)
    if statement is None:  # no ON CONFLICT: look the ids up first (repeats are still refused)
        return _insert_after_lookup

    def insert_rows(connection: Connection, rows: list[NewSelection]) -> dict[str, _Row]:
        result = connection.execute(statement, [_values(n) for n in rows])
        return {cid: (row_id, player, task) for row_id, cid, player, task in result}

    return insert_rows


def _on_conflict_do_nothing(dialect: str) -> Executable | None:
    """``INSERT ... ON CONFLICT (client_id) DO NOTHING RETURNING`` in ``dialect``, if it has it."""
    returned = (_TABLE.c.id, _TABLE.c.client_id, _TABLE.c.player_id, _TABLE.c.task_id)
    if dialect == "postgresql":
        from sqlalchemy.dialects import postgresql

        pg = postgresql.insert(_TABLE).on_conflict_do_nothing(index_elements=[_TABLE.c.client_id])
        return pg.returning(*returned)
    if dialect == "sqlite":
        from sqlalchemy.dialects import sqlite

        lite = sqlite.insert(_TABLE).on_conflict_do_nothing(index_elements=[_TABLE.c.client_id])
        return lite.returning(*returned)
    return None


def _insert_after_lookup(connection: Connection, rows: list[NewSelection]) -> dict[str, _Row]:
    stored = _existing_rows(connection, {n.client_id for n in rows})
    fresh = [n for n in rows if n.client_id not in stored]
    if not fresh:
        return {}
    statement = insert(_TABLE).returning(_TABLE.c.id, _TABLE.c.client_id)
    result = connection.execute(statement, [_values(n) for n in fresh])
    by_id = {n.client_id: n for n in fresh}
    return {cid: (row_id, by_id[cid].player_id, by_id[cid].task_id) for row_id, cid in result}


def _client_id(new: NewSelection) -> str:
    return new.client_id


def _existing_rows(connection: Connection, client_ids: set[str]) -> dict[str, _Row]:
    rows = connection.execute(
        select(_TABLE.c.client_id, _TABLE.c.id, _TABLE.c.player_id, _TABLE.c.task_id).where(
            _TABLE.c.client_id.in_(client_ids)
        )
    )
    return {cid: (row_id, player, task) for cid, row_id, player, task in rows}


def _settle(
    batch: list[NewSelection], inserted: set[str], owners: dict[str, _Row], done: dict[str, int]
) -> list[Stored]:
    """One result per submit: the first submit of a newly stored client id is new, others repeat."""
    results = []
    answered: set[str] = set()
    for new in batch:
        row_id, player, task = owners[new.client_id]
        is_new = new.client_id in inserted and new.client_id not in answered
        answered.add(new.client_id)
        results.append(Stored(row_id, not is_new, player, task, done[player]))
    return results


def _deliver(waiters: list[_Waiter], outcomes: list[Outcome]) -> None:
    """Resolve each waiter; an event loop is woken once for all of its waiters."""
    by_loop: dict[asyncio.AbstractEventLoop, list[tuple[asyncio.Future[Stored], Outcome]]]
    by_loop = defaultdict(list)
    for waiter, outcome in zip(waiters, outcomes, strict=True):
        if isinstance(waiter, _LoopWaiter):
            by_loop[waiter.loop].append((waiter.future, outcome))
        elif waiter.set_running_or_notify_cancel():  # False: cancelled, nobody waits
            _settle_future(waiter, outcome)
    for loop, settled in by_loop.items():
        try:
            loop.call_soon_threadsafe(_resolve, settled)
        except RuntimeError:  # the loop is closed: nobody waits any more
            log.warning("an event loop closed with %d submits waiting", len(settled))


def _resolve(settled: list[tuple[asyncio.Future[Stored], Outcome]]) -> None:
    for future, outcome in settled:
        if not future.done():  # done: the request was cancelled (the client went away)
            _settle_future(future, outcome)


def _settle_future(future: Future[Stored] | asyncio.Future[Stored], outcome: Outcome) -> None:
    if isinstance(outcome, BaseException):
        future.set_exception(outcome)
    else:
        future.set_result(outcome)


def _values(new: NewSelection) -> dict[str, Any]:
    return {
        "player_id": new.player_id,
        "task_id": new.task_id,
        "outcome": new.outcome,
        "selected": list(new.selected),
        "client_id": new.client_id,
        "synthetic": new.synthetic,
        "gold_agreement": new.gold_agreement,
        "supersedes_id": new.supersedes_id,
        "created_at": new.created_at or utcnow(),
    }


def _done_counts(connection: Connection, player_ids: set[str]) -> dict[str, int]:
    rows = connection.execute(
        select(_TABLE.c.player_id, func.count(func.distinct(_TABLE.c.task_id)))
        .where(_TABLE.c.player_id.in_(player_ids))
        .group_by(_TABLE.c.player_id)
    )
    counts = {p: 0 for p in player_ids}
    counts.update({p: int(n) for p, n in rows})
    return counts
