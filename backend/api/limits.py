"""Abuse limits: a request-body size cap (413), an in-memory sliding-window rate limiter and
the per-player + per-address check of the submit routes (429)."""

from __future__ import annotations

import json
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable

from fastapi import HTTPException, Request, status
from starlette.concurrency import run_in_threadpool
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from backend.api import errors


class BodySizeLimit:
    """ASGI middleware: refuse bodies over ``limit`` bytes with 413 before the app sees them."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Buffer the body up to the limit, then replay it to the app."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope["headers"]).get(b"content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > self.limit):
            await self._refuse(send)
            return
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                return  # client went away
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.limit:
                await self._refuse(send)
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _refuse(self, send: Send) -> None:
        payload = json.dumps({"detail": errors.BODY_TOO_LARGE.format(limit=self.limit)}).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(payload)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": payload})


class RateLimiter:
    """At most ``limit`` events per ``window`` seconds per key (memory bounded to ``max_keys``)."""

    def __init__(self, limit: int, window: float = 60.0, max_keys: int = 100_000) -> None:
        self.limit = limit
        self.window = window
        self.max_keys = max_keys
        self._events: OrderedDict[str, deque[float]] = OrderedDict()
        self._lock = threading.Lock()

    def retry_after(self, key: str) -> int:
        """0 if an event for ``key`` is allowed now (and counts it), else seconds to wait."""
        now = time.monotonic()
        with self._lock:
            events = self._events.get(key)
            if events is None:
                events = self._events[key] = deque()
                if len(self._events) > self.max_keys:
                    self._events.popitem(last=False)
            self._events.move_to_end(key)
            while events and events[0] <= now - self.window:
                events.popleft()
            if len(events) >= self.limit:
                return max(1, int(events[0] + self.window - now + 0.999))
            events.append(now)
            return 0

    def refund(self, key: str) -> None:
        """Forget the newest event of ``key`` (it was refused by another limit after all)."""
        with self._lock:
            events = self._events.get(key)
            if events:
                events.pop()


def client_address(request: Request) -> str:
    """The client's address, as the new-player limit keys it.

    uvicorn replaces the peer address by ``X-Forwarded-For`` only for connections from its
    trusted proxies (``FORWARDED_ALLOW_IPS``, default loopback), so a client cannot pick its key.
    """
    return request.client.host if request.client else "unknown"


def too_many_requests(template: str, wait: int) -> HTTPException:
    """429 with ``Retry-After`` and the error ``template`` filled with the wait."""
    return HTTPException(
        status.HTTP_429_TOO_MANY_REQUESTS,
        template.format(seconds=wait),
        headers={"Retry-After": str(wait)},
    )


async def check_submit_limits(
    request: Request,
    player_limiter: RateLimiter,
    player_id: str,
    already_stored: Callable[[], bool],
) -> None:
    """429 if the player or, all its players together, the client address is over its limit.

    The player's limit goes first, so one player flooding alone cannot use up the budget of
    everyone behind the same address. The address refuses nothing ``already_stored`` (called in
    a worker thread, only then): a retry of a stored submit gets its stored answer whenever the
    player's limit lets it. A submit the address refuses is refunded to the player: it counts
    against neither limit.
    """
    wait = player_limiter.retry_after(player_id)
    if wait:
        raise too_many_requests(errors.RATE_LIMITED, wait)
    wait = request.app.state.address_limiter.retry_after(client_address(request))
    if wait and not await run_in_threadpool(already_stored):
        player_limiter.refund(player_id)
        raise too_many_requests(errors.ADDRESS_RATE_LIMITED, wait)
