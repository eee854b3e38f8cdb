"""The describe round: ``GET /api/describe-tasks/next`` and ``POST /api/descriptions``.

A player sees an environment with one object highlighted and describes it with lexicon
symbols. The description is stored exactly once (the client_id decides) together with the
identification task it becomes (environment x description), which other players, never its
author, are then assigned; their selections are training data like any other.
"""

from __future__ import annotations

import hashlib
from functools import partial

import numpy as np
from fastapi import APIRouter, HTTPException, Request, status
from fastapi.responses import JSONResponse
from sqlalchemy import select
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from annotation_db.description_queries import existing_human_description_client_ids
from annotation_db.models import HumanDescription
from annotation_db.queries import (
    NewHumanDescription,
    append_human_description,
    human_description_counts,
)
from backend.api import errors
from backend.api.deps import AdminDep, PlayerDep, PlayerIdDep, ServicesDep, SessionDep
from backend.api.limits import check_submit_limits
from backend.api.routes.environments import image_url, outlines
from backend.api.routes.lexicon import serving_lexicon
from backend.api.schemas import (
    DescribeTaskOut,
    HumanDescriptionCreate,
    HumanDescriptionOut,
)
from backend.identification.lexicon import Lexicon
from backend.services.assignment import sync_new_tasks
from backend.services.bootstrap import Services
from backend.services.catalog import EnvironmentInfo
from backend.services.descriptions import DescriptionRejected, check_description, task_text
from backend.services.stats import description_success

router = APIRouter(prefix="/api", tags=["describe round"])


def _order(player_id: str, environment_id: str, object_id: str) -> int:
    """The object's place in the player's own random order (breaks coverage ties)."""
    digest = hashlib.sha256(f"{player_id}:{environment_id}:{object_id}".encode()).digest()
    return int.from_bytes(digest[:8], "big")


def _described_by(session: Session, player_id: str) -> set[tuple[str, str]]:
    """The (environment, object) pairs the player has described."""
    rows = session.execute(
        select(HumanDescription.environment_id, HumanDescription.target).where(
            HumanDescription.player_id == player_id
        )
    )
    return {(env, target) for env, target in rows}


def choose_target(services: Services, player_id: str) -> tuple[EnvironmentInfo, str] | None:
    """The (environment, object) with the fewest human descriptions, preferring ones the player
    has not described yet; ties follow the player's own random order."""
    with services.factory() as session:
        counts = human_description_counts(session)
        mine = _described_by(session, player_id)
    pairs = [
        (info, oid)
        for info in services.catalog.environments.values()
        for oid in info.object_ids
    ]
    if not pairs:
        return None
    return min(
        pairs,
        key=lambda p: (
            (p[0].id, p[1]) in mine,
            counts.get((p[0].id, p[1]), 0),
            _order(player_id, p[0].id, p[1]),
        ),
    )


def game_lexicon(services: Services) -> Lexicon:
    """The serving model's lexicon: its symbols, and the relations it has parameters for."""
    return serving_lexicon(services)


@router.get(
    "/describe-tasks/config",
    responses={200: {"description": "how often the game plays a describe round"}},
)
def describe_config(services: ServicesDep) -> dict[str, int]:
    """``describe_every``: every n-th round of the game is a describe round (0: never)."""
    return {"describe_every": services.settings.describe_every}


@router.get(
    "/describe-tasks/next",
    response_model=DescribeTaskOut,
    responses={404: {"description": "there is no environment yet"}},
)
def next_describe_task(services: ServicesDep, player: PlayerDep) -> DescribeTaskOut:
    """An environment and a target object for the player holding X-Player-Token to describe."""
    chosen = choose_target(services, player.id)
    if chosen is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, errors.NO_DESCRIBE_TASK)
    info, target = chosen
    objects = outlines(info)
    lexicon = game_lexicon(services)
    return DescribeTaskOut(
        environment_id=info.id,
        image_url=image_url(info.id),
        image_width=info.image_width,
        image_height=info.image_height,
        target=next(o for o in objects if o.id == target),
        objects=objects,
        lexicon=list(lexicon.symbols),
        relations=list(lexicon.relations),
    )


def _rejected(message: str, lexicon: Lexicon) -> JSONResponse:
    """A 422 that names what is wrong and lists the words the player may use."""
    return JSONResponse(
        {"detail": message, "lexicon": list(lexicon.symbols), "relations": list(lexicon.relations)},
        status_code=422,
    )


def _check_target(info: EnvironmentInfo | None, body: HumanDescriptionCreate) -> EnvironmentInfo:
    if info is None:
        raise HTTPException(
            422,
            errors.ENVIRONMENT_NOT_FOUND.format(id=body.environment_id),
        )
    if body.target not in info.object_ids:
        raise HTTPException(
            422,
            errors.UNKNOWN_TARGET.format(
                target=body.target, environment=info.id, objects=", ".join(info.object_ids)
            ),
        )
    return info


def _stored(services: Services, client_id: str) -> bool:
    with services.factory() as session:
        return bool(existing_human_description_client_ids(session, [client_id]))


async def _rate_limit(request: Request, services: Services, player_id: str, client_id: str) -> None:
    limiter = request.app.state.describe_limiter
    await check_submit_limits(request, limiter, player_id, partial(_stored, services, client_id))


def model_reading(
    services: Services, info: EnvironmentInfo, symbols: tuple[str, ...]
) -> dict[str, object] | None:
    """The object the serving model thinks ``symbols`` mean there, and its probability."""
    served = services.registry.current
    if served is None:
        return None
    p = served.proba_if_readable(info.environment, symbols)
    if p is None:
        return None
    best = int(np.argmax(p))
    return {"object_id": info.object_ids[best], "probability": float(p[best])}


def _store(services: Services, new: NewHumanDescription) -> tuple[HumanDescription, int, bool]:
    """Store the description and make its task servable here at once: (row, task id, duplicate)."""
    row, task, duplicate = append_human_description(services.factory, new)
    with services.factory() as session:
        sync_new_tasks(session, services.catalog)
    return row, task.id, duplicate


@router.post(
    "/descriptions",
    response_model=HumanDescriptionOut,
    status_code=status.HTTP_201_CREATED,
    responses={
        200: {"model": HumanDescriptionOut, "description": "a repeat of a stored client_id"},
        409: {"description": "the client_id was used by another player"},
        422: {"description": "unknown environment, target or symbol (the lexicon is listed)"},
    },
)
async def submit_description(
    body: HumanDescriptionCreate, request: Request, player_id: PlayerIdDep
) -> JSONResponse:
    """Store the player's description of the target and the task it becomes (exactly once)."""
    services: Services = request.app.state.services
    info = _check_target(services.catalog.environments.get(body.environment_id), body)
    lexicon = game_lexicon(services)
    try:
        parsed = check_description(body.symbols, lexicon)
    except DescriptionRejected as exc:
        return _rejected(str(exc), lexicon)
    await _rate_limit(request, services, player_id, body.client_id)
    symbols, text = parsed.words, task_text(parsed, lexicon)
    new = NewHumanDescription(player_id, info.id, body.target, symbols, text, body.client_id)
    row, task_id, duplicate = await run_in_threadpool(_store, services, new)
    if duplicate and row.player_id != player_id:
        raise HTTPException(status.HTTP_409_CONFLICT, errors.DESCRIPTION_CLIENT_ID_CONFLICT)
    stored_info = services.catalog.environments[row.environment_id]
    return JSONResponse(
        {
            "description_id": row.id,
            "task_id": task_id,
            "duplicate": duplicate,
            "model_says": model_reading(services, stored_info, tuple(row.symbols)),
        },
        status_code=status.HTTP_200_OK if duplicate else status.HTTP_201_CREATED,
    )


@router.get("/admin/description-stats", dependencies=[AdminDep])
def description_stats(services: ServicesDep, session: SessionDep) -> dict[str, object]:
    """Per environment: generated (current model) and human descriptions, with how often
    people identified the target from them (share of selections that include it)."""
    served = services.registry.current
    return {
        "model_version": served.version if served is not None else None,
        "rows": description_success(
            session, services.catalog, served.model if served is not None else None
        ),
    }
