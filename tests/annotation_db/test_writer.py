"""The group-commit writer: every acknowledged submit stored once, repeats answered, not stored."""

from __future__ import annotations

import asyncio
import uuid

from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.models import Selection
from annotation_db.queries import NewSelection, append_selection, create_player
from annotation_db.session import transaction
from annotation_db.writer import SelectionWriter, Stored


def _rows(factory: sessionmaker[Session]) -> tuple[int, int]:
    with factory() as session:
        return (
            session.scalar(select(func.count()).select_from(Selection)) or 0,
            session.scalar(select(func.count(func.distinct(Selection.client_id)))) or 0,
        )


def test_many_submits_with_repeats_store_each_client_id_once(
    factory: sessionmaker[Session], one_task: int
) -> None:
    writer = SelectionWriter(factory)
    ids = [str(uuid.uuid4()) for _ in range(200)]
    futures = [
        writer.submit(NewSelection("p1", one_task, "selected", ("a",), cid))
        for cid in ids + ids[:50]  # 50 repeats, some in the same batch as their first
    ]
    results = [f.result(timeout=30) for f in futures]
    writer.close()
    assert _rows(factory) == (200, 200)
    assert sum(not r.duplicate for r in results) == 200
    first = {ids[i]: results[i].selection_id for i in range(200)}
    assert all(results[200 + i].selection_id == first[ids[i]] for i in range(50))
    assert all(r.duplicate for r in results[200:])
    assert results[-1].player_done == 1  # one task, answered many times


def test_a_row_stored_by_another_writer_is_reported_as_a_repeat(
    factory: sessionmaker[Session], one_task: int
) -> None:
    with transaction(factory) as session:
        create_player(session, "p2", "two", "token-2")
    client_id = str(uuid.uuid4())
    other, _ = append_selection(factory, NewSelection("p2", one_task, "none", (), client_id))
    writer = SelectionWriter(factory)
    stored = writer.submit(NewSelection("p1", one_task, "skip", (), client_id)).result(timeout=30)
    writer.close()
    assert stored.duplicate and stored.selection_id == other.id and stored.player_id == "p2"
    assert _rows(factory) == (1, 1)


def test_a_failing_submit_fails_alone(factory: sessionmaker[Session], one_task: int) -> None:
    writer = SelectionWriter(factory)
    bad = writer.submit(NewSelection("p1", 424242, "skip", (), str(uuid.uuid4())))  # no task
    good = writer.submit(NewSelection("p1", one_task, "skip", (), str(uuid.uuid4())))
    assert not good.result(timeout=30).duplicate
    assert bad.exception(timeout=30) is not None
    writer.close()
    assert _rows(factory) == (1, 1)


def test_awaited_submits_from_an_event_loop_are_each_answered_once(
    factory: sessionmaker[Session], one_task: int
) -> None:
    writer = SelectionWriter(factory)
    ids = [str(uuid.uuid4()) for _ in range(300)]

    async def submit_all() -> list[Stored]:
        return await asyncio.gather(
            *(
                writer.store(NewSelection("p1", one_task, "selected", ("a",), cid))
                for cid in ids + ids[:30]
            )
        )

    results = asyncio.run(submit_all())
    writer.close()
    assert _rows(factory) == (300, 300)
    assert [r.duplicate for r in results] == [False] * 300 + [True] * 30
    assert len({r.selection_id for r in results[:300]}) == 300
    assert [r.selection_id for r in results[300:]] == [r.selection_id for r in results[:30]]


def test_a_batch_mixing_new_and_stored_client_ids_answers_each_right(
    factory: sessionmaker[Session], one_task: int
) -> None:
    with transaction(factory) as session:
        create_player(session, "p2", "two", "token-2")
    stored_before = [str(uuid.uuid4()) for _ in range(20)]
    earlier = {
        cid: append_selection(factory, NewSelection("p2", one_task, "none", (), cid))[0].id
        for cid in stored_before
    }
    fresh = [str(uuid.uuid4()) for _ in range(40)]
    writer = SelectionWriter(factory)
    mixed = [cid for pair in zip(fresh, stored_before + stored_before, strict=True) for cid in pair]
    futures = [writer.submit(NewSelection("p1", one_task, "skip", (), cid)) for cid in mixed]
    results = dict(zip(mixed, (f.result(timeout=30) for f in futures), strict=False))
    writer.close()
    assert _rows(factory) == (60, 60)
    for cid in stored_before:
        assert results[cid].duplicate and results[cid].selection_id == earlier[cid]
        assert results[cid].player_id == "p2"
    assert not any(results[cid].duplicate for cid in fresh)
    assert all(results[cid].player_id == "p1" for cid in fresh)


def test_a_cancelled_submit_does_not_stop_the_writer(
    factory: sessionmaker[Session], one_task: int
) -> None:
    writer = SelectionWriter(factory)
    cancelled = [
        writer.submit(NewSelection("p1", one_task, "skip", (), str(uuid.uuid4())))
        for _ in range(50)
    ]
    for future in cancelled:
        future.cancel()  # the request went away before its row was committed
    later = writer.submit(NewSelection("p1", one_task, "skip", (), str(uuid.uuid4())))
    assert not later.result(timeout=30).duplicate
    writer.close()
    stored, _ = _rows(factory)
    assert 1 <= stored <= 51  # a cancelled submit may still be stored, once


def test_an_awaited_submit_whose_request_is_cancelled_leaves_the_others_answered(
    factory: sessionmaker[Session], one_task: int
) -> None:
    writer = SelectionWriter(factory)

    async def scenario() -> Stored:
        gone = asyncio.ensure_future(
            writer.store(NewSelection("p1", one_task, "skip", (), str(uuid.uuid4())))
        )
        await asyncio.sleep(0)
        gone.cancel()
        return await writer.store(NewSelection("p1", one_task, "skip", (), str(uuid.uuid4())))

    assert not asyncio.run(scenario()).duplicate
    writer.close()
