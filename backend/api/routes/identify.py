"""``POST /identify``: P(o | D; E) for a stored environment, a scene, or an image.

The stored-environment path is ``async`` and touches only memory (catalogue + model registry);
scenes and images are rendered or segmented in the thread pool.
"""

from __future__ import annotations

import asyncio
import json
from collections import OrderedDict

from fastapi import APIRouter, HTTPException, Request, Response, status
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from backend.api import errors
from backend.api.schemas import IdentifyRequest, IdentifyResponse
from backend.identification.environment import Environment, InvalidEnvironmentError
from backend.identification.lexicon import DescriptionError, UnknownSymbolError
from backend.services.bootstrap import Services
from backend.services.identify import (
    IdentifyError,
    RankedObject,
    environment_from_image,
    environment_from_scene,
    score_objects,
)

router = APIRouter(tags=["identify"])


class AnswerCache:
    """Encoded answers for (model version, stored environment, symbols): both are immutable."""

    def __init__(self, max_size: int) -> None:
        self._answers: OrderedDict[tuple[str, str, tuple[str, ...], str], bytes] = OrderedDict()
        self._max_size = max_size

    def get(self, key: tuple[str, str, tuple[str, ...], str]) -> bytes | None:
        """The cached answer, if any."""
        return self._answers.get(key)

    def put(self, key: tuple[str, str, tuple[str, ...], str], answer: bytes) -> None:
        """Keep an answer (oldest first out)."""
        if self._max_size <= 0:
            return
        self._answers[key] = answer
        if len(self._answers) > self._max_size:
            self._answers.popitem(last=False)


def _encode(objects: list[RankedObject], version: str) -> bytes:
    # Plain JSON on the hot path; the shape is IdentifyResponse, as documented.
    return json.dumps(
        {
            "objects": [
                {"id": o.id, "probability": o.probability, "contributions": o.contributions}
                for o in objects
            ],
            "model_version": version,
        },
        separators=(",", ":"),
    ).encode()


def _unprocessable(detail: str, **extra: object) -> JSONResponse:
    return JSONResponse({"detail": detail, **extra}, status_code=422)


#: Scenes and images cost a render or a segmentation each: at most this many at once, so a
#: flood of them queues instead of taking every worker thread from the game.
HEAVY_AT_ONCE = 2


async def _environment(request: Request, services: Services, body: IdentifyRequest) -> Environment:
    if body.environment_id is not None:
        info = services.catalog.environments.get(body.environment_id)
        if info is None:
            raise IdentifyError(errors.ENVIRONMENT_NOT_FOUND.format(id=body.environment_id))
        return info.environment
    heavy: asyncio.Semaphore = request.app.state.heavy_identify
    async with heavy:
        if body.scene is not None:
            return await run_in_threadpool(environment_from_scene, body.scene)
        assert body.image is not None  # the schema requires exactly one source
        return await run_in_threadpool(
            environment_from_image,
            body.image,
            body.labels,
            body.depth,
            services.settings.max_image_pixels,
        )


@router.post(
    "/identify",
    response_model=IdentifyResponse,
    responses={422: {"description": "unknown symbol, unknown environment, unusable image"}},
)
async def identify(body: IdentifyRequest, request: Request) -> Response:
    """Every object's probability of being the one the description means."""
    services: Services = request.app.state.services
    served = services.registry.current  # read once: a swap mid-request cannot mix models
    if served is None:
        raise HTTPException(status.HTTP_409_CONFLICT, errors.NO_MODEL)
    lexicon = served.model.lexicon_
    try:
        symbols = lexicon.parse(body.description)
    except UnknownSymbolError as exc:
        return _unprocessable(str(exc), lexicon=list(lexicon.symbols))
    except DescriptionError as exc:
        return _unprocessable(str(exc), lexicon=list(lexicon.symbols))
    cache: AnswerCache = request.app.state.identify_cache
    key = (served.version, body.environment_id or "", symbols, body.listener)
    if body.environment_id is not None and (answer := cache.get(key)) is not None:
        return Response(answer, media_type="application/json")
    try:
        env = await _environment(request, services, body)
        answer = _encode(score_objects(served, env, symbols, body.listener), served.version)
    except (IdentifyError, InvalidEnvironmentError) as exc:
        return _unprocessable(str(exc))
    if body.environment_id is not None:
        cache.put(key, answer)
    return Response(answer, media_type="application/json")
