"""The app factory: ``create_app(settings)`` wires services, routers, limits and error format."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import sys
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from backend.api import errors
from backend.api.deps import TokenCache
from backend.api.limits import BodySizeLimit, RateLimiter
from backend.api.routes import (
    admin,
    describe,
    descriptions,
    environments,
    health,
    identify,
    lexicon,
    pages,
    players,
    selections,
    tasks,
)
from backend.api.routes.identify import HEAVY_AT_ONCE, AnswerCache
from backend.api.routes.pages import FRONTEND_DIR
from backend.services.bootstrap import Services, start_services
from backend.settings import Settings, get_settings

log = logging.getLogger(__name__)
#: How often each process checks the store for a model version another process activated.
MODEL_POLL_SECONDS = 5.0
PLAYERS_PER_MINUTE_PER_CLIENT = 30
GIL_SWITCH_SECONDS = 0.0005
ROUTERS = (
    health,
    lexicon,
    players,
    tasks,
    selections,
    descriptions,
    environments,
    identify,
    describe,
    admin,
    pages,
)


def _validation_message(exc: RequestValidationError) -> str:
    problems = []
    for error in exc.errors()[:5]:
        where = ".".join(str(p) for p in error.get("loc", ()) if p != "body") or "body"
        message = str(error.get("msg", "invalid")).removeprefix("Value error, ")
        problems.append(f"{where}: {message}")
    return errors.VALIDATION.format(problems="; ".join(problems))


async def _on_validation_error(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    return JSONResponse({"detail": _validation_message(exc)}, status_code=422)


async def _on_http_error(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    detail = exc.detail
    if exc.status_code == status.HTTP_404_NOT_FOUND and detail == "Not Found":
        detail = errors.NOT_FOUND
    elif exc.status_code == status.HTTP_405_METHOD_NOT_ALLOWED:
        detail = errors.METHOD_NOT_ALLOWED
    return JSONResponse({"detail": str(detail)}, status_code=exc.status_code, headers=exc.headers)


async def _poll_active_model(services: Services) -> None:
    while True:
        await asyncio.sleep(MODEL_POLL_SECONDS)
        try:
            await run_in_threadpool(services.registry.load_active, services.factory)
        except Exception:  # a transient database error must not stop the polling
            log.exception("checking for a new model version failed")


ERROR_SCHEMA = {
    "type": "object",
    "title": "Error",
    "properties": {
        "detail": {"type": "string", "description": "what is wrong and how to fix it"},
        "lexicon": {"type": "array", "items": {"type": "string"}},
        "relations": {"type": "array", "items": {"type": "string"}},
    },
    "required": ["detail"],
}


def _openapi_with_string_errors(app: FastAPI) -> Callable[[], dict[str, Any]]:
    """The schema with every 4xx documented as ``{"detail": str}``, as the app answers."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(
                title=app.title, version=app.version, summary=app.summary, routes=app.routes
            )
            schemas = schema.setdefault("components", {}).setdefault("schemas", {})
            schemas["HTTPValidationError"] = ERROR_SCHEMA
            schemas["Error"] = ERROR_SCHEMA
            error = {
                "description": "an error a person can act on",
                "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}},
            }
            for path in schema.get("paths", {}).values():
                for operation in path.values():
                    operation.setdefault("responses", {}).setdefault("4XX", error)
            app.openapi_schema = schema
        return app.openapi_schema

    return openapi


Lifespan = Callable[[FastAPI], contextlib.AbstractAsyncContextManager[None]]


def _lifespan(
    settings: Settings, services: Services | None, on_ready: Callable[[], None] | None
) -> Lifespan:
    """Start-up and shutdown: the services, the model-version poller, the GIL switch interval."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # The selection writer thread needs the GIL for a moment between its database calls;
        # with the default 5 ms switch interval a busy event loop makes it wait that long each
        # time, which caps submits at a few hundred per second.
        previous_switch = sys.getswitchinterval()
        sys.setswitchinterval(GIL_SWITCH_SECONDS)
        app.state.services = services or await run_in_threadpool(start_services, settings)
        poller = asyncio.create_task(_poll_active_model(app.state.services))
        if on_ready is not None:
            on_ready()
        try:
            yield
        finally:
            poller.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await poller
            if services is None:
                app.state.services.close()
            sys.setswitchinterval(previous_switch)

    return lifespan


def _add_state(app: FastAPI, settings: Settings) -> None:
    """The in-memory limits and caches of one app."""
    app.state.submit_limiter = RateLimiter(settings.submit_rate_per_minute)
    app.state.describe_limiter = RateLimiter(settings.describe_rate_per_minute)
    app.state.address_limiter = RateLimiter(settings.submit_rate_per_address_per_minute)
    app.state.player_limiter = RateLimiter(PLAYERS_PER_MINUTE_PER_CLIENT)
    app.state.token_cache = TokenCache()
    app.state.identify_cache = AnswerCache(settings.identify_cache_size)
    app.state.heavy_identify = asyncio.Semaphore(HEAVY_AT_ONCE)
    app.state.guess_cache = {}


def create_app(
    settings: Settings | None = None,
    services: Services | None = None,
    on_ready: Callable[[], None] | None = None,
) -> FastAPI:
    """The FastAPI app; start-up migrates, seeds on first start and loads the model.

    ``services`` replaces the start-up (tests); ``on_ready`` runs once the app can serve.
    """
    settings = settings or get_settings()
    app = FastAPI(
        title="Deixis",
        summary="Identify objects from symbolic descriptions; the annotation game's backend.",
        version="0.1.0",
        lifespan=_lifespan(settings, services, on_ready),
    )
    _add_state(app, settings)
    app.add_exception_handler(RequestValidationError, _on_validation_error)
    app.add_exception_handler(StarletteHTTPException, _on_http_error)
    for module in ROUTERS:
        app.include_router(module.router)
    app.mount("/static", StaticFiles(directory=FRONTEND_DIR, check_dir=False), name="static")
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST"],
            allow_headers=["Content-Type", "X-Player-Token", "Authorization"],
        )
    app.add_middleware(BodySizeLimit, limit=settings.max_body_bytes)
    app.openapi = _openapi_with_string_errors(app)  # type: ignore[method-assign]
    return app
