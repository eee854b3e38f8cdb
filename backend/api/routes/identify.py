"""``POST /identify``: P(o | D; E) for a stored environment, a scene, or an image.

The stored-environment path is ``async`` and touches only memory (catalogue + model registry):
the body is validated from its bytes in one call, the model's per-symbol scores of the
environment are computed once per model version (``services.identify.symbol_table``), and each
request sums and normalises them and writes the answer with msgspec. Scenes and images are
rendered or segmented in the thread pool.
"""

from __future__ import annotations

import asyncio
from collections import OrderedDict

from fastapi import APIRouter, HTTPException, Request, Response, status
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from backend.api import errors
from backend.api.fast_json import encode, request_body, validated_body
from backend.api.schemas import IdentifyRequest, IdentifyResponse
from backend.identification.environment import Environment, InvalidEnvironmentError
from backend.identification.lexicon import DescriptionError, UnknownSymbolError
from backend.services.bootstrap import Services
from backend.services.identify import (
    IdentifyError,
    Scores,
    environment_from_image,
    environment_from_scene,
    score,
)
from backend.services.registry import ServedModel

router = APIRouter(tags=["identify"])

_Key = tuple[str, str, tuple[str, ...], str]


class AnswerCache:
    """Encoded answers for (model version, stored environment, symbols): both are immutable."""

    def __init__(self, max_size: int) -> None:
        self._answers: OrderedDict[_Key, bytes] = OrderedDict()
        self._max_size = max_size

    def get(self, key: _Key) -> bytes | None:
        """The cached answer, if any."""
        return self._answers.get(key)

    def put(self, key: _Key, answer: bytes) -> None:
        """Keep an answer (oldest first out)."""
        if self._max_size <= 0:
            return
        self._answers[key] = answer
        if len(self._answers) > self._max_size:
            self._answers.popitem(last=False)


def _encode(scores: Scores, version: str) -> bytes:
    """The answer in the shape of IdentifyResponse, as JSON bytes."""
    terms = scores.terms
    objects = [
        {"id": oid, "probability": p, "contributions": dict(zip(terms, row, strict=True))}
        for oid, p, row in zip(
            scores.object_ids, scores.probabilities, scores.contributions, strict=True
        )
    ]
    return encode({"objects": objects, "model_version": version})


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


def _symbols(served: ServedModel, description: str) -> tuple[str, ...] | JSONResponse:
    """The parsed description, or the 422 answer naming the unknown word and the lexicon."""
    try:
        return served.parse(description)
    except (UnknownSymbolError, DescriptionError) as exc:
        return _unprocessable(str(exc), lexicon=list(served.model.lexicon_.symbols))


@router.post(
    "/identify",
    response_model=IdentifyResponse,
    responses={422: {"description": "unknown symbol, unknown environment, unusable image"}},
    openapi_extra=request_body(IdentifyRequest),
)
async def identify(request: Request) -> Response:
    """Every object's probability of being the one the description means.

    The body is an IdentifyRequest: a description and exactly one source (stored environment
    id, scene, or image).
    """
    body = await validated_body(request, IdentifyRequest)
    services: Services = request.app.state.services
    served = services.registry.current  # read once: a swap mid-request cannot mix models
    if served is None:
        raise HTTPException(status.HTTP_409_CONFLICT, errors.NO_MODEL)
    symbols = _symbols(served, body.description)
    if isinstance(symbols, JSONResponse):
        return symbols
    cache: AnswerCache = request.app.state.identify_cache
    key = (served.version, body.environment_id or "", symbols, body.listener)
    if body.environment_id is not None and (answer := cache.get(key)) is not None:
        return Response(answer, media_type="application/json")
    try:
        env = await _environment(request, services, body)
        answer = _encode(score(served, env, symbols, body.listener), served.version)
    except (IdentifyError, InvalidEnvironmentError) as exc:
        return _unprocessable(str(exc))
    if body.environment_id is not None:
        cache.put(key, answer)
    return Response(answer, media_type="application/json")
