"""Dependencies of the routes: the services, a database session, the player, the admin check."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Request, status
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from annotation_db.models import Player
from annotation_db.queries import hash_token, player_by_token
from backend.api import errors
from backend.services.admin_token import token_matches
from backend.services.bootstrap import Services

MAX_TOKEN_LENGTH = 200


async def get_services(request: Request) -> Services:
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


class TokenCache:
    """Player id by token hash, so the submit hot path skips the database (bounded LRU)."""

    def __init__(self, max_size: int = 100_000) -> None:
        self._ids: OrderedDict[str, str] = OrderedDict()
        self._max_size = max_size

    def get(self, token_hash: str) -> str | None:
        """The cached player id of ``token_hash``."""
        player_id = self._ids.get(token_hash)
        if player_id is not None:
            self._ids.move_to_end(token_hash)
        return player_id

    def put(self, token_hash: str, player_id: str) -> None:
        """Remember a verified token."""
        self._ids[token_hash] = player_id
        if len(self._ids) > self._max_size:
            self._ids.popitem(last=False)


def _lookup_player_id(services: Services, token: str) -> str | None:
    with services.factory() as session:
        player = player_by_token(session, token)
        return player.id if player is not None else None


async def get_player_id(
    request: Request,
    x_player_token: Annotated[str | None, Header(max_length=MAX_TOKEN_LENGTH)] = None,
) -> str:
    """The id of the player whose token is in X-Player-Token, from memory when seen before."""
    if not x_player_token:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, errors.PLAYER_TOKEN_MISSING)
    cache: TokenCache = request.app.state.token_cache
    token_hash = hash_token(x_player_token)
    player_id = cache.get(token_hash)
    if player_id is None:
        services = request.app.state.services
        player_id = await run_in_threadpool(_lookup_player_id, services, x_player_token)
        if player_id is None:
            raise HTTPException(status.HTTP_401_UNAUTHORIZED, errors.PLAYER_TOKEN_INVALID)
        cache.put(token_hash, player_id)
    return player_id


PlayerIdDep = Annotated[str, Depends(get_player_id)]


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
