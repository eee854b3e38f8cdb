"""Training data from the store, built only through ``backend.identification.dataset``.

The 0.005 floor lives in :func:`backend.identification.dataset.target_distribution`; this module
never builds a target on its own.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sqlalchemy.orm import Session

from annotation_db.models import EnvironmentRow, Selection, Task
from annotation_db.queries import all_environments, all_tasks, current_selections
from backend.identification.dataset import Dataset, Identification, target_distribution
from backend.identification.environment import Environment


def environment_from_row(row: EnvironmentRow) -> Environment:
    """The model's :class:`Environment` of a stored environment."""
    return Environment(
        name=row.id,
        object_ids=tuple(row.object_ids),
        features=np.asarray(row.features, dtype=np.float64),
        feature_names=tuple(row.feature_names),
        category=row.category,
    )


@dataclass(frozen=True)
class TrainingSnapshot:
    """The dataset to train on, the selections it came from, and a hash identifying both."""

    dataset: Dataset
    selection_ids: tuple[int, ...]
    sha256: str


def _snapshot_hash(selections: Sequence[Selection]) -> str:
    digest = hashlib.sha256()
    for s in selections:
        digest.update(json.dumps([s.id, s.task_id, sorted(s.selected)]).encode("utf-8"))
    return digest.hexdigest()


def training_snapshot(session: Session, include_synthetic: bool) -> TrainingSnapshot:
    """Current (not superseded) 'selected' answers: human ones, plus the synthetic seed if asked.

    'none' and 'skip' answers are stored but never trained on.
    """
    environments = {row.id: environment_from_row(row) for row in all_environments(session)}
    tasks: dict[int, Task] = {t.id: t for t in all_tasks(session)}
    selections = current_selections(session, synthetic=None if include_synthetic else False)
    identifications = [
        Identification(
            environment=tasks[s.task_id].environment_id,
            description=tuple(tasks[s.task_id].description.text.split()),
            selected=tuple(s.selected),
            annotator=s.player_id,
            synthetic=s.synthetic,
        )
        for s in selections
    ]
    dataset = Dataset(environments, identifications)
    return TrainingSnapshot(dataset, tuple(s.id for s in selections), _snapshot_hash(selections))


def selection_target(session: Session, selection_id: int) -> np.ndarray:
    """The target distribution of one stored 'selected' answer, in the environment's order."""
    selection = session.get(Selection, selection_id)
    if selection is None:
        raise KeyError(f"no selection {selection_id}")
    task = session.get(Task, selection.task_id)
    assert task is not None  # foreign key
    return target_distribution(task.environment.object_ids, selection.selected)
