"""Group commit for selections: one writer thread stores queued submits in shared transactions.

Each submit is still its own row, acknowledged only after the transaction holding it commits,
and exactly-once still rests on UNIQUE(client_id): a batch that collides with a row another
process stored meanwhile is rolled back and retried row by row.
"""

from __future__ import annotations

import logging
import queue
import threading
from concurrent.futures import Future
from dataclasses import dataclass

from sqlalchemy import func, insert, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.models import Selection, utcnow
from annotation_db.queries import NewSelection, append_selection
from annotation_db.session import writer_turn

log = logging.getLogger(__name__)
MAX_BATCH = 256


@dataclass(frozen=True)
class Stored:
    """The outcome of one submit: the row that holds it and the player's count of done tasks."""

    selection_id: int
    duplicate: bool
    player_id: str
    task_id: int
    player_done: int


_Item = tuple[NewSelection, "Future[Stored]"]


class SelectionWriter:
    """Queues selections and commits them in batches on a daemon thread."""

    def __init__(self, factory: sessionmaker[Session]) -> None:
        self._factory = factory
        self._queue: queue.Queue[_Item | None] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="selection-writer", daemon=True)
        self._thread.start()

    def submit(self, new: NewSelection) -> Future[Stored]:
        """Queue ``new``; the future resolves once it is committed (or found to be a repeat)."""
        future: Future[Stored] = Future()
        self._queue.put((new, future))
        return future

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
            self._store(batch)
            if stop:
                return

    def _store(self, batch: list[_Item]) -> None:
        try:
            results = self._store_batch([new for new, _ in batch])
        except IntegrityError:
            results = None
        except Exception as exc:  # database down, disk full: every submit of the batch fails
            log.exception("storing %d selections failed", len(batch))
            for _, future in batch:
                future.set_exception(exc)
            return
        if results is None:  # a collision with another process: settle row by row
            for new, future in batch:
                self._store_one(new, future)
            return
        for (_, future), stored in zip(batch, results, strict=True):
            future.set_result(stored)

    def _store_one(self, new: NewSelection, future: Future[Stored]) -> None:
        try:
            row, duplicate = append_selection(self._factory, new)
            with self._factory() as session:
                done = _done_counts(session, {row.player_id})[row.player_id]
            future.set_result(Stored(row.id, duplicate, row.player_id, row.task_id, done))
        except Exception as exc:
            future.set_exception(exc)

    def _store_batch(self, batch: list[NewSelection]) -> list[Stored]:
        with writer_turn(self._factory), self._factory() as session, session.begin():
            owners = _existing_rows(session, {n.client_id for n in batch})
            fresh: dict[str, NewSelection] = {}
            for new in batch:
                if new.client_id not in owners:
                    fresh.setdefault(new.client_id, new)
            if fresh:
                rows = session.execute(
                    insert(Selection).returning(Selection.id, Selection.client_id),
                    [_values(n) for n in fresh.values()],
                )
                owners.update(
                    {
                        cid: (row_id, fresh[cid].player_id, fresh[cid].task_id)
                        for row_id, cid in rows
                    }
                )
            done = _done_counts(session, {player for _, player, _ in owners.values()})
        return _settle(batch, fresh, owners, done)


_Row = tuple[int, str, int]  # selection id, player id, task id


def _existing_rows(session: Session, client_ids: set[str]) -> dict[str, _Row]:
    rows = session.execute(
        select(Selection.client_id, Selection.id, Selection.player_id, Selection.task_id).where(
            Selection.client_id.in_(client_ids)
        )
    )
    return {cid: (row_id, player, task) for cid, row_id, player, task in rows}


def _settle(
    batch: list[NewSelection],
    fresh: dict[str, NewSelection],
    owners: dict[str, _Row],
    done: dict[str, int],
) -> list[Stored]:
    """One result per submit: the first submit of a newly stored client id is new, others repeat."""
    results = []
    answered: set[str] = set()
    for new in batch:
        row_id, player, task = owners[new.client_id]
        is_new = new.client_id in fresh and new.client_id not in answered
        answered.add(new.client_id)
        results.append(Stored(row_id, not is_new, player, task, done[player]))
    return results


def _values(new: NewSelection) -> dict[str, object]:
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


def _done_counts(session: Session, player_ids: set[str]) -> dict[str, int]:
    rows = session.execute(
        select(Selection.player_id, func.count(func.distinct(Selection.task_id)))
        .where(Selection.player_id.in_(player_ids))
        .group_by(Selection.player_id)
    )
    counts = {p: 0 for p in player_ids}
    counts.update({p: int(n) for p, n in rows})
    return counts
