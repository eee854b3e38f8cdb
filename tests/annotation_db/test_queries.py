"""Queries: exactly-once appends under concurrent writers, supersession, training data."""

from __future__ import annotations

import threading
import uuid

import numpy as np
import pytest
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.models import ModelVersion, Selection
from annotation_db.queries import (
    NewSelection,
    activate_model_version,
    active_model_version,
    active_version_name,
    append_selection,
    current_selections,
    player_by_token,
)
from annotation_db.session import transaction
from annotation_db.training import selection_target, training_snapshot
from backend.identification.dataset import TARGET_FLOOR


def _count(factory: sessionmaker[Session]) -> int:
    with factory() as session:
        return session.scalar(select(func.count()).select_from(Selection)) or 0


def test_player_is_found_by_token_only(factory: sessionmaker[Session], one_task: int) -> None:
    with factory() as session:
        player = player_by_token(session, "token-1")
        assert player is not None and player.id == "p1"
        assert player_by_token(session, "token-2") is None


def test_concurrent_submits_of_one_client_id_store_one_row(
    factory: sessionmaker[Session], one_task: int
) -> None:
    task_id = one_task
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


def test_a_failed_insert_stores_nothing(factory: sessionmaker[Session], one_task: int) -> None:
    with pytest.raises(IntegrityError):
        append_selection(factory, NewSelection("p1", 9999, "selected", ("a",), "cid-000001"))
    assert _count(factory) == 0


def test_corrections_supersede_and_targets_use_the_dataset_floor(
    factory: sessionmaker[Session], one_task: int
) -> None:
    task_id = one_task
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


def test_snapshot_hash_changes_with_the_data(factory: sessionmaker[Session], one_task: int) -> None:
    task_id = one_task
    append_selection(factory, NewSelection("p1", task_id, "selected", ("a",), "cid-3aaaa"))
    with factory() as session:
        before = training_snapshot(session, include_synthetic=True).sha256
    append_selection(factory, NewSelection("p1", task_id, "selected", ("b",), "cid-4aaaa"))
    with factory() as session:
        after = training_snapshot(session, include_synthetic=True).sha256
    assert before != after


def test_the_active_version_name_is_read_without_its_parameters(
    factory: sessionmaker[Session],
) -> None:
    with transaction(factory) as session:
        assert active_version_name(session) is None
        for name in ("v1", "v2", "v3"):
            session.add(_version(name, active=name != "v3"))  # after a crash two claim it
    with factory() as session:
        assert active_version_name(session) == "v2"  # the newest active one
        row = active_model_version(session)
        assert row is not None and row.version == "v2"
        v1 = session.scalar(select(ModelVersion.id).where(ModelVersion.version == "v1"))
        assert v1 is not None
        activate_model_version(session, v1)
        session.commit()
        assert active_version_name(session) == "v1"


def _version(name: str, active: bool) -> ModelVersion:
    return ModelVersion(
        version=name,
        parameters={"format": "test"},
        training_hash="0" * 64,
        training_selection_ids=[],
        n_identifications=0,
        include_synthetic=True,
        metrics={},
        active=active,
    )
