"""``POST /api/players``: start playing; returns the token for X-Player-Token."""

from __future__ import annotations

import secrets
import uuid
from typing import Annotated

from fastapi import APIRouter, Body, HTTPException, Request, status

from annotation_db.queries import create_player
from annotation_db.session import transaction
from backend.api import errors
from backend.api.deps import ServicesDep
from backend.api.schemas import PlayerCreate, PlayerOut
from backend.services.names import clean_display_name

router = APIRouter(prefix="/api", tags=["players"])
ANONYMOUS = "anonymous"


@router.post("/players", response_model=PlayerOut, status_code=status.HTTP_201_CREATED)
def new_player(
    request: Request, services: ServicesDep, body: Annotated[PlayerCreate | None, Body()] = None
) -> PlayerOut:
    """A new player; the display name is cleaned of control characters (null: anonymous)."""
    client = request.client.host if request.client else "unknown"
    wait = request.app.state.player_limiter.retry_after(client)
    if wait:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            errors.RATE_LIMITED.format(seconds=wait),
            headers={"Retry-After": str(wait)},
        )
    name = clean_display_name(body.display_name or "") if body else ""
    token = secrets.token_urlsafe(32)
    player_id = uuid.uuid4().hex
    with transaction(services.factory) as session:
        create_player(session, player_id, name or ANONYMOUS, token)
    return PlayerOut(player_id=player_id, token=token, display_name=name or ANONYMOUS)
