"""``GET /api/tasks/next``: the player's next task (never others' answers, never the gold flag)."""

from __future__ import annotations

import math

from fastapi import APIRouter, HTTPException, status

from backend.api import errors
from backend.api.deps import PlayerDep, ServicesDep
from backend.api.routes.environments import image_url, outlines
from backend.api.schemas import Progress, TaskOut
from backend.services.assignment import next_task

router = APIRouter(prefix="/api/tasks", tags=["tasks"])


def progress_goal(done: int, n_tasks: int, player_goal: int) -> int:
    """The goal shown beside ``done``: the next multiple of ``player_goal``, at most every task."""
    rounds = max(1, math.ceil(done / player_goal))
    return min(n_tasks, rounds * player_goal)


def progress(done: int, n_tasks: int, player_goal: int) -> Progress:
    """Done and goal (:func:`progress_goal`)."""
    return Progress(done=done, goal=progress_goal(done, n_tasks, player_goal))


@router.get(
    "/next",
    response_model=TaskOut,
    responses={404: {"description": "the player has seen every task"}},
)
def get_next_task(services: ServicesDep, player: PlayerDep) -> TaskOut:
    """The next task for the player holding X-Player-Token."""
    settings = services.settings
    task, done = next_task(
        services.factory,
        services.catalog,
        services.registry,
        services.disagreement,
        player.id,
        settings.selections_per_task,
        settings.gold_share,
    )
    if task is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, errors.NO_TASKS_LEFT)
    info = services.catalog.environments[task.environment_id]
    return TaskOut(
        task_id=task.id,
        environment_id=info.id,
        description=task.description,
        image_url=image_url(info.id),
        image_width=info.image_width,
        image_height=info.image_height,
        objects=outlines(info),
        progress=progress(done, len(services.catalog.tasks), settings.player_goal),
    )
