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
import json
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
        self._sqlite = _SqliteBatch(factory, bind) if bind.dialect.name == "sqlite" else None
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
        # In client-id order, so two writers inserting the same ids lock them alike
        # (PostgreSQL) and cannot deadlock.
        rows = sorted(fresh.values(), key=_client_id)
        if self._sqlite is not None:
            stored = self._sqlite.store_all_new(rows)
            if stored is not None:  # every client id was new (the usual case)
                owners, done = stored
                return _settle(batch, set(owners), owners, done)
        with writer_turn(self._factory), self._engine.begin() as connection:
            owners = self._insert(connection, rows)
            inserted = set(owners)
            stored_before = set(fresh) - inserted
            if stored_before:
                owners.update(_existing_rows(connection, stored_before))
            done = _done_counts(connection, {player for _, player, _ in owners.values()})
        return _settle(batch, inserted, owners, done)


_Row = tuple[int, str, int]  # selection id, player id, task id

_COLUMNS = (
    "player_id",
    "task_id",
    "outcome",
    "selected",
    "client_id",
    "synthetic",
    "gold_agreement",
    "supersedes_id",
    "created_at",
)
_SQLITE_SUMMARY = (
    "SELECT changes(), "
    "(SELECT json_group_array(json_array(client_id, id, player_id, task_id)) FROM selections"
    " WHERE client_id IN ({client_ids})), "
    "(SELECT json_group_object(player_id, n) FROM (SELECT player_id, COUNT(DISTINCT task_id)"
    " AS n FROM selections WHERE player_id IN ({players}) GROUP BY player_id))"
)


class _SqliteBatch:
    """A batch in two statements whose answers are one row each, for SQLite.

    SQLite's driver lets go of the GIL at every row it steps through, and the writer thread
    then waits for the busy event loop to hand it back each time; so the batch is one
    multi-row ``INSERT ... ON CONFLICT DO NOTHING`` (one step) and one ``SELECT`` answering
    ``changes()``, the rows' ids and the players' done counts as JSON (one step). When
    ``changes()`` shows that some client id was stored before, the batch is rolled back and
    the caller stores it the general way (``RETURNING`` tells new rows from repeats).
    """

    def __init__(self, factory: sessionmaker[Session], engine: Engine) -> None:
        self._factory = factory
        self._engine = engine
        dialect = engine.dialect
        types = [_TABLE.c[name].type.dialect_impl(dialect) for name in _COLUMNS]
        processors = [t.bind_processor(dialect) for t in types]
        self._processors = [p or _identity for p in processors]
        self._inserts: dict[int, str] = {}

    def store_all_new(
        self, rows: list[NewSelection]
    ) -> tuple[dict[str, _Row], dict[str, int]] | None:
        """Store ``rows`` if none of their client ids is stored yet (else store nothing: None)."""
        players = sorted({n.player_id for n in rows})
        summary = _SQLITE_SUMMARY.format(
            client_ids=", ".join("?" * len(rows)), players=", ".join("?" * len(players))
        )
        with (
            writer_turn(self._factory),
            self._engine.connect() as connection,
            connection.begin() as transaction,
        ):
            connection.exec_driver_sql(self._insert_sql(len(rows)), self._parameters(rows))
            found = connection.exec_driver_sql(
                summary, (*(n.client_id for n in rows), *players)
            ).one()
            changed, owners_json, done_json = found
            if changed != len(rows):
                transaction.rollback()  # store nothing; the caller stores it the general way
                return None
        owners = {
            cid: (row_id, player, task) for cid, row_id, player, task in json.loads(owners_json)
        }
        done = {p: 0 for p in players}
        done.update(json.loads(done_json))
        return owners, done

    def _insert_sql(self, n: int) -> str:
        sql = self._inserts.get(n)
        if sql is None:
            one = "(" + ", ".join("?" * len(_COLUMNS)) + ")"
            sql = (
                f"INSERT INTO selections ({', '.join(_COLUMNS)}) VALUES "
                + ", ".join([one] * n)
                + " ON CONFLICT (client_id) DO NOTHING"
            )
            self._inserts[n] = sql
        return sql

    def _parameters(self, rows: list[NewSelection]) -> tuple[Any, ...]:
        processors = self._processors
        parameters: list[Any] = []
        for new in rows:
            values = _values(new)
            parameters.extend(p(values[c]) for p, c in zip(processors, _COLUMNS, strict=True))
        return tuple(parameters)


def _identity(value: Any) -> Any:
    return value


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
