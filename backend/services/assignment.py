"""Task assignment: which task a player sees next.

1. Never a task the player has answered (selected, none or skip) before, nor one made from a
   description the player wrote (the describe round).
2. With probability ``gold_share``, a gold task (one with an unambiguous answer), if any is left.
3. Otherwise the tasks with the fewest human answers, until each has ``selections_per_task``.
4. Then the tasks where the current model and the players disagree most:
   KL(mean human target || model prediction).
Ties are broken by a per-player random order (a hash of player and task), so players see
tasks in different orders, reproducibly.
"""

from __future__ import annotations

import hashlib
import random
import threading
import time
from collections import defaultdict

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.queries import (
    authored_task_ids,
    current_selections,
    human_counts_per_task,
    player_task_ids,
    tasks_after,
)
from backend.identification.dataset import target_distribution
from backend.services.catalog import Catalog, TaskInfo
from backend.services.registry import ModelRegistry


def player_order(player_id: str, task_id: int) -> int:
    """The task's place in the player's own random order."""
    digest = hashlib.sha256(f"{player_id}:{task_id}".encode()).digest()
    return int.from_bytes(digest[:8], "big")


class DisagreementCache:
    """KL(mean human target || model) per task: recomputed when the model changes, and when new
    answers arrived at most every ``max_age`` seconds (it reads every human answer)."""

    def __init__(self, max_age: float = 30.0) -> None:
        self._version: str | None = None
        self._n_human = -1
        self._computed_at = 0.0
        self._max_age = max_age
        self._scores: dict[int, float] = {}
        self._lock = threading.Lock()

    def scores(
        self, session: Session, catalog: Catalog, registry: ModelRegistry, n_human: int
    ) -> dict[int, float]:
        """Disagreement per task that has human answers."""
        served = registry.current
        version = served.version if served else None
        with self._lock:
            old = time.monotonic() - self._computed_at > self._max_age
            stale = n_human != self._n_human and old
            if version != self._version or stale:
                self._scores = _disagreements(session, catalog, registry)
                self._version, self._n_human = version, n_human
                self._computed_at = time.monotonic()
            return self._scores


def _disagreements(session: Session, catalog: Catalog, registry: ModelRegistry) -> dict[int, float]:
    served = registry.current
    if served is None:
        return {}
    targets: dict[int, list[np.ndarray]] = defaultdict(list)
    for s in current_selections(session, synthetic=False):
        task = catalog.tasks.get(s.task_id)
        if task is not None:
            env = catalog.environments[task.environment_id].environment
            targets[s.task_id].append(target_distribution(env.object_ids, s.selected))
    scores = {}
    for task_id, ts in targets.items():
        task = catalog.tasks[task_id]
        env = catalog.environments[task.environment_id].environment
        model_p = served.proba_if_readable(env, task.symbols)
        if model_p is None:  # a task this model cannot read has no disagreement to rank by
            continue
        p = np.mean(ts, axis=0)
        q = np.clip(model_p, 1e-12, None)
        scores[task_id] = float(np.sum(p * np.log(p / q)))
    return scores


#: How far below the newest known task id a sync looks for tasks committed late.
SYNC_LOOKBACK_IDS = 20


def sync_new_tasks(session: Session, catalog: Catalog) -> int:
    """Add the tasks other processes stored since the catalogue was read (describe rounds make
    tasks); returns how many were added. One indexed query on the tasks' primary key."""
    # Ids may commit out of order on PostgreSQL (sequences): look back a little.
    newest = max(catalog.tasks, default=0) - SYNC_LOOKBACK_IDS
    added = 0
    for task_id, environment_id, text, is_gold, gold in tasks_after(session, newest):
        if environment_id in catalog.environments and task_id not in catalog.tasks:
            answer = tuple(gold) if gold else None
            catalog.tasks[task_id] = TaskInfo(task_id, environment_id, text, is_gold, answer)
            added += 1
    return added


def next_task(
    factory: sessionmaker[Session],
    catalog: Catalog,
    registry: ModelRegistry,
    disagreement: DisagreementCache,
    player_id: str,
    selections_per_task: int,
    gold_share: float,
) -> tuple[TaskInfo | None, int]:
    """The next task for ``player_id`` (None when every task is answered) and how many are done."""
    with factory() as session:
        sync_new_tasks(session, catalog)
        answered = player_task_ids(session, player_id)
        # A player never identifies the object of a description they wrote themselves.
        unseen = answered | authored_task_ids(session, player_id)
        candidates = [t for t in catalog.tasks.values() if t.id not in unseen]
        if not candidates:
            return None, len(answered)
        rng = random.Random(f"{player_id}:{len(answered)}")
        gold = [t for t in candidates if t.is_gold]
        if gold and rng.random() < gold_share:
            return min(gold, key=lambda t: player_order(player_id, t.id)), len(answered)
        counts = human_counts_per_task(session)
        needy = [t for t in candidates if counts.get(t.id, 0) < selections_per_task]
        if needy:
            best = min(needy, key=lambda t: (counts.get(t.id, 0), player_order(player_id, t.id)))
            return best, len(answered)
        scores = disagreement.scores(session, catalog, registry, sum(counts.values()))
    best = max(candidates, key=lambda t: (scores.get(t.id, 0.0), -player_order(player_id, t.id)))
    return best, len(answered)
