"""``POST /api/selections``: store an answer exactly once (the client_id decides)."""

from __future__ import annotations

from functools import partial

import numpy as np
from fastapi import APIRouter, HTTPException, Request, Response, status
from fastapi.exceptions import RequestValidationError
from starlette.concurrency import run_in_threadpool

from annotation_db.queries import NewSelection, existing_client_ids
from annotation_db.writer import Stored
from backend.api import errors
from backend.api.deps import MAX_TOKEN_LENGTH, get_player_id
from backend.api.fast_json import encode, request_body, validated_body
from backend.api.limits import check_submit_limits
from backend.api.routes.tasks import progress_goal
from backend.api.schemas import SelectionCreate, SelectionOut
from backend.services.agreement import jaccard
from backend.services.assignment import sync_new_tasks
from backend.services.bootstrap import Services
from backend.services.catalog import TaskInfo

router = APIRouter(prefix="/api", tags=["selections"])


GuessCache = dict[tuple[str, int], bytes]


def _model_guess(services: Services, task: TaskInfo, cache: GuessCache) -> bytes:
    """The serving model's guess for the task as JSON (a ModelGuess, or null), per version."""
    served = services.registry.current
    if served is None:
        return b"null"
    key = (served.version, task.id)
    guess = cache.get(key)
    if guess is None:
        env = services.catalog.environments[task.environment_id].environment
        p = served.proba_if_readable(env, task.symbols)
        guess = b"null" if p is None else encode(
            {
                "object_id": env.object_ids[int(np.argmax(p))],
                "probabilities": dict(zip(env.object_ids, p.tolist(), strict=True)),
            }
        )
        if len(cache) > 100_000:  # old versions' guesses
            cache.clear()
        cache[key] = guess
    return guess


def _answer(stored: Stored, guess: bytes, goal: int) -> bytes:
    """The SelectionOut of a stored submit as JSON; the guess comes encoded (cached)."""
    return b"".join(
        (
            b'{"selection_id":%d,"duplicate":%s,"model_guess":'
            % (stored.selection_id, b"true" if stored.duplicate else b"false"),
            guess,
            b',"progress":{"done":%d,"goal":%d}}' % (stored.player_done, goal),
        )
    )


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


#: X-Player-Token as FastAPI documents the header of ``deps.get_player_id``.
PLAYER_TOKEN_HEADER = {
    "name": "x-player-token",
    "in": "header",
    "required": False,
    "schema": {
        "anyOf": [{"type": "string", "maxLength": MAX_TOKEN_LENGTH}, {"type": "null"}],
        "title": "X-Player-Token",
    },
}


async def _player_id(request: Request) -> str:
    """The player of X-Player-Token: ``deps.get_player_id`` without FastAPI's dependency solving."""
    token = request.headers.get("x-player-token")
    if token is not None and len(token) > MAX_TOKEN_LENGTH:
        raise RequestValidationError(
            [
                {
                    "type": "string_too_long",
                    "loc": ("header", "x-player-token"),
                    "msg": f"String should have at most {MAX_TOKEN_LENGTH} characters",
                    "input": token,
                }
            ]
        )
    return await get_player_id(request, token)


def _stored(services: Services, client_id: str) -> bool:
    with services.factory() as session:
        return bool(existing_client_ids(session, [client_id]))


async def _rate_limit(request: Request, services: Services, player_id: str, client_id: str) -> None:
    limiter = request.app.state.submit_limiter
    await check_submit_limits(request, limiter, player_id, partial(_stored, services, client_id))


@router.post(
    "/selections",
    response_model=SelectionOut,
    status_code=status.HTTP_201_CREATED,
    responses={
        200: {"model": SelectionOut, "description": "a repeat of a stored client_id"},
        422: {"description": "the body is not a SelectionCreate, or the token is too long"},
    },
    openapi_extra={**request_body(SelectionCreate), "parameters": [PLAYER_TOKEN_HEADER]},
)
async def submit_selection(request: Request) -> Response:
    """Append the player's answer; a repeated client_id returns the first one (200).

    The body is a SelectionCreate, the player's token in X-Player-Token. Validation and the
    model's guess run in memory; the row is stored by the group-commit writer and acknowledged
    only once committed.
    """
    player_id = await _player_id(request)
    body = await validated_body(request, SelectionCreate)
    services: Services = request.app.state.services
    task = services.catalog.tasks.get(body.task_id)
    if task is None:  # perhaps a task another replica stored since this one read its catalogue
        task = await run_in_threadpool(_task_stored_elsewhere, services, body.task_id)
    if task is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, errors.TASK_NOT_FOUND)
    _check_objects(services, task, body.selected)
    await _rate_limit(request, services, player_id, body.client_id)
    selected = tuple(dict.fromkeys(body.selected))  # drop repeats, keep click order
    gold = None
    if task.is_gold and task.gold_answer and body.outcome == "selected":
        gold = jaccard(frozenset(selected), frozenset(task.gold_answer))
    new = NewSelection(player_id, task.id, body.outcome, selected, body.client_id, False, gold)
    stored = await services.writer.store(new)
    if stored.duplicate and stored.player_id != player_id:
        raise HTTPException(status.HTTP_409_CONFLICT, errors.CLIENT_ID_CONFLICT)
    if stored.duplicate:
        task = services.catalog.tasks[stored.task_id]
    elif body.outcome != "skip":
        services.retrainer.selection_added()
    settings = services.settings
    goal = progress_goal(stored.player_done, len(services.catalog.tasks), settings.player_goal)
    guess = _model_guess(services, task, request.app.state.guess_cache)
    return Response(
        _answer(stored, guess, goal),
        status_code=status.HTTP_200_OK if stored.duplicate else status.HTTP_201_CREATED,
        media_type="application/json",
    )
