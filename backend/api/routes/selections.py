"""``POST /api/selections``: store an answer exactly once (the client_id decides)."""

from __future__ import annotations

import asyncio

import numpy as np
from fastapi import APIRouter, HTTPException, Request, status
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from annotation_db.queries import NewSelection
from backend.api import errors
from backend.api.deps import PlayerIdDep
from backend.api.routes.tasks import progress
from backend.api.schemas import SelectionCreate, SelectionOut
from backend.services.agreement import jaccard
from backend.services.assignment import sync_new_tasks
from backend.services.bootstrap import Services
from backend.services.catalog import TaskInfo

router = APIRouter(prefix="/api", tags=["selections"])


GuessCache = dict[tuple[str, int], dict[str, object]]


def _model_guess(services: Services, task: TaskInfo, cache: GuessCache) -> dict[str, object] | None:
    """The serving model's guess for the task (the shape of ModelGuess), cached per version."""
    served = services.registry.current
    if served is None:
        return None
    key = (served.version, task.id)
    guess = cache.get(key)
    if guess is None:
        env = services.catalog.environments[task.environment_id].environment
        p = served.model.predict_proba(env, task.symbols)
        guess = {
            "object_id": env.object_ids[int(np.argmax(p))],
            "probabilities": {oid: float(v) for oid, v in zip(env.object_ids, p, strict=True)},
        }
        if len(cache) > 100_000:  # old versions' guesses
            cache.clear()
        cache[key] = guess
    return guess


def _check_objects(services: Services, task: TaskInfo, selected: list[str]) -> None:
    objects = services.catalog.environments[task.environment_id].object_ids
    unknown = sorted(set(selected) - set(objects))
    if unknown:
        raise HTTPException(
            422,
            errors.UNKNOWN_OBJECTS.format(
                unknown=", ".join(unknown),
                environment=task.environment_id,
                objects=", ".join(objects),
            ),
        )


def _task_stored_elsewhere(services: Services, task_id: int) -> TaskInfo | None:
    """Pick up the tasks other processes stored (describe rounds make tasks), then look again."""
    with services.factory() as session:
        sync_new_tasks(session, services.catalog)
    return services.catalog.tasks.get(task_id)


def _rate_limit(request: Request, player_id: str) -> None:
    wait = request.app.state.submit_limiter.retry_after(player_id)
    if wait:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            errors.RATE_LIMITED.format(seconds=wait),
            headers={"Retry-After": str(wait)},
        )


@router.post(
    "/selections",
    response_model=SelectionOut,
    status_code=status.HTTP_201_CREATED,
    responses={200: {"model": SelectionOut, "description": "a repeat of a stored client_id"}},
)
async def submit_selection(
    body: SelectionCreate, request: Request, player_id: PlayerIdDep
) -> JSONResponse:
    """Append the player's answer; a repeated client_id returns the first one (200).

    Validation and the model's guess run in memory; the row is stored by the group-commit
    writer and acknowledged only once committed.
    """
    services: Services = request.app.state.services
    task = services.catalog.tasks.get(body.task_id)
    if task is None:  # perhaps a task another replica stored since this one read its catalogue
        task = await run_in_threadpool(_task_stored_elsewhere, services, body.task_id)
    if task is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, errors.TASK_NOT_FOUND)
    _check_objects(services, task, body.selected)
    _rate_limit(request, player_id)
    selected = tuple(dict.fromkeys(body.selected))  # drop repeats, keep click order
    gold = None
    if task.is_gold and task.gold_answer and body.outcome == "selected":
        gold = jaccard(frozenset(selected), frozenset(task.gold_answer))
    new = NewSelection(player_id, task.id, body.outcome, selected, body.client_id, False, gold)
    stored = await asyncio.wrap_future(services.writer.submit(new))
    if stored.duplicate and stored.player_id != player_id:
        raise HTTPException(status.HTTP_409_CONFLICT, errors.CLIENT_ID_CONFLICT)
    if stored.duplicate:
        task = services.catalog.tasks[stored.task_id]
    elif body.outcome != "skip":
        services.retrainer.selection_added()
    done = progress(stored.player_done, len(services.catalog.tasks), services.settings.player_goal)
    # Plain JSON on the hot path; the shape is SelectionOut, as documented.
    return JSONResponse(
        {
            "selection_id": stored.selection_id,
            "duplicate": stored.duplicate,
            "model_guess": _model_guess(services, task, request.app.state.guess_cache),
            "progress": {"done": done.done, "goal": done.goal},
        },
        status_code=status.HTTP_200_OK if stored.duplicate else status.HTTP_201_CREATED,
    )
