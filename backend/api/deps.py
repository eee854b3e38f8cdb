"""Dependencies of the routes: the services, a database session, the player, the admin check."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Request, status
from sqlalchemy.orm import Session

from annotation_db.models import Player
from annotation_db.queries import player_by_token
from backend.api import errors
from backend.services.admin_token import token_matches
from backend.services.bootstrap import Services

MAX_TOKEN_LENGTH = 200


def get_services(request: Request) -> Services:
    """The app's services (made by ``create_app``)."""
    return request.app.state.services


ServicesDep = Annotated[Services, Depends(get_services)]


def get_db(services: ServicesDep) -> Iterator[Session]:
    """A session for one request."""
    with services.factory() as session:
        yield session


SessionDep = Annotated[Session, Depends(get_db)]


def get_player(
    session: SessionDep,
    x_player_token: Annotated[str | None, Header(max_length=MAX_TOKEN_LENGTH)] = None,
) -> Player:
    """The player whose token is in X-Player-Token (401 without a valid one)."""
    if not x_player_token:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, errors.PLAYER_TOKEN_MISSING)
    player = player_by_token(session, x_player_token)
    if player is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, errors.PLAYER_TOKEN_INVALID)
    return player


PlayerDep = Annotated[Player, Depends(get_player)]


def require_admin(
    services: ServicesDep,
    authorization: Annotated[str | None, Header(max_length=MAX_TOKEN_LENGTH)] = None,
) -> None:
    """Refuse without ``Authorization: Bearer <admin token>`` (compared in constant time)."""
    scheme, _, token = (authorization or "").partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            errors.ADMIN_TOKEN_MISSING,
            headers={"WWW-Authenticate": "Bearer"},
        )
    if not token_matches(token.strip(), services.admin_token):
        raise HTTPException(status.HTTP_403_FORBIDDEN, errors.ADMIN_TOKEN_INVALID)


AdminDep = Depends(require_admin)
