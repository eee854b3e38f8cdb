"""Queries: exactly-once appends under concurrent writers, supersession, training data."""

from __future__ import annotations

import threading
import uuid

import numpy as np
import pytest
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.masks import encode_mask, mask_outline
from annotation_db.models import EnvironmentRow, Selection, Task
from annotation_db.queries import (
    NewSelection,
    append_selection,
    create_player,
    current_selections,
    get_or_create_description,
    player_by_token,
)
from annotation_db.session import transaction
from annotation_db.training import selection_target, training_snapshot
from backend.identification.dataset import TARGET_FLOOR


def _seed_one_task(factory: sessionmaker[Session]) -> int:
    mask = np.zeros((10, 20), bool)
    with transaction(factory) as session:
        masks = []
        for x in (2, 8, 14):
            m = mask.copy()
            m[3:7, x : x + 4] = True
            masks.append(m)
        session.add(
            EnvironmentRow(
                id="t1",
                category=1,
                image_png=b"png",
                image_width=20,
                image_height=10,
                object_ids=["a", "b", "c"],
                masks=[encode_mask(m) for m in masks],
                outlines=[mask_outline(m) for m in masks],
                feature_names=["x", "y"],
                features=[[0.2, 0.5], [0.5, 0.5], [0.8, 0.5]],
            )
        )
        description = get_or_create_description(session, "left")
        session.flush()
        task = Task(environment_id="t1", description_id=description.id, is_gold=False)
        session.add(task)
        create_player(session, "p1", "one", "token-1")
        session.flush()
        return task.id


def _count(factory: sessionmaker[Session]) -> int:
    with factory() as session:
        return session.scalar(select(func.count()).select_from(Selection)) or 0


def test_player_is_found_by_token_only(factory: sessionmaker[Session]) -> None:
    _seed_one_task(factory)
    with factory() as session:
        player = player_by_token(session, "token-1")
        assert player is not None and player.id == "p1"
        assert player_by_token(session, "token-2") is None


def test_concurrent_submits_of_one_client_id_store_one_row(
    factory: sessionmaker[Session],
) -> None:
    task_id = _seed_one_task(factory)
    client_id = str(uuid.uuid4())
    results: list[tuple[int, bool]] = []
    barrier = threading.Barrier(8)

    def submit() -> None:
        barrier.wait()
        row, duplicate = append_selection(
            factory, NewSelection("p1", task_id, "selected", ("a",), client_id)
        )
        results.append((row.id, duplicate))

    threads = [threading.Thread(target=submit) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert _count(factory) == 1
    assert len({row_id for row_id, _ in results}) == 1
    assert sorted(d for _, d in results) == [False] + [True] * 7


def test_a_failed_insert_stores_nothing(factory: sessionmaker[Session]) -> None:
    _seed_one_task(factory)
    with pytest.raises(IntegrityError):
        append_selection(factory, NewSelection("p1", 9999, "selected", ("a",), "cid-000001"))
    assert _count(factory) == 0


def test_corrections_supersede_and_targets_use_the_dataset_floor(
    factory: sessionmaker[Session],
) -> None:
    task_id = _seed_one_task(factory)
    first, _ = append_selection(
        factory, NewSelection("p1", task_id, "selected", ("c",), "cid-1aaaa")
    )
    fixed, _ = append_selection(
        factory,
        NewSelection("p1", task_id, "selected", ("a", "b"), "cid-2aaaa", supersedes_id=first.id),
    )
    with factory() as session:
        assert [s.id for s in current_selections(session)] == [fixed.id]
        original = session.get(Selection, first.id)
        assert original is not None and original.selected == ["c"]  # never updated in place
        snapshot = training_snapshot(session, include_synthetic=True)
        target = selection_target(session, fixed.id)
    assert [i.selected for i in snapshot.dataset.identifications] == [("a", "b")]
    assert snapshot.selection_ids == (fixed.id,)
    np.testing.assert_allclose(
        target, [(1 - TARGET_FLOOR) / 2, (1 - TARGET_FLOOR) / 2, TARGET_FLOOR]
    )


def test_snapshot_hash_changes_with_the_data(factory: sessionmaker[Session]) -> None:
    task_id = _seed_one_task(factory)
    append_selection(factory, NewSelection("p1", task_id, "selected", ("a",), "cid-3aaaa"))
    with factory() as session:
        before = training_snapshot(session, include_synthetic=True).sha256
    append_selection(factory, NewSelection("p1", task_id, "selected", ("b",), "cid-4aaaa"))
    with factory() as session:
        after = training_snapshot(session, include_synthetic=True).sha256
    assert before != after
