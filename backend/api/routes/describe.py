"""``POST /describe``: the shortest descriptions under which the model picks the target.

Stored environments are described in memory (a few hundred microseconds); scenes are rendered
and extracted in the thread pool, sharing ``/identify``'s limit on heavy requests.
"""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter, HTTPException, Request, status
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from backend.api import errors
from backend.api.describe_schemas import DescribeRequest, DescribeResponse
from backend.identification.describe import TargetError, describe
from backend.identification.environment import Environment, InvalidEnvironmentError
from backend.identification.pragmatics import rsa_describe
from backend.services.bootstrap import Services
from backend.services.identify import IdentifyError, environment_from_scene

router = APIRouter(tags=["describe"])
#: Used when the app has no shared semaphore for heavy requests (``/identify``'s).
_FALLBACK_HEAVY = asyncio.Semaphore(2)


async def _environment(request: Request, services: Services, body: DescribeRequest) -> Environment:
    if body.environment_id is not None:
        info = services.catalog.environments.get(body.environment_id)
        if info is None:
            raise IdentifyError(errors.ENVIRONMENT_NOT_FOUND.format(id=body.environment_id))
        return info.environment
    assert body.scene is not None  # the schema requires exactly one source
    heavy: asyncio.Semaphore = getattr(request.app.state, "heavy_identify", _FALLBACK_HEAVY)
    async with heavy:
        return await run_in_threadpool(environment_from_scene, body.scene)


def _generate(model: Any, env: Environment, body: DescribeRequest) -> list[dict[str, object]]:
    if body.method == "rsa":
        found = rsa_describe(model, env, body.target, body.max_symbols, body.top_k)
    else:
        found = describe(
            model, env, body.target, body.max_symbols, body.top_k, listener=body.listener
        )
    return [d.to_dict() for d in found]


@router.post(
    "/describe",
    response_model=DescribeResponse,
    responses={
        409: {"description": "no model is trained yet"},
        422: {"description": "unknown environment or target, invalid scene"},
    },
)
async def describe_target(body: DescribeRequest, request: Request) -> Any:
    """The target's best descriptions (exact search or RSA), best first."""
    services: Services = request.app.state.services
    served = services.registry.current  # read once: a swap mid-request cannot mix models
    if served is None:
        raise HTTPException(status.HTTP_409_CONFLICT, errors.NO_MODEL)
    try:
        env = await _environment(request, services, body)
        descriptions = _generate(served.model, env, body)
    except (IdentifyError, TargetError, InvalidEnvironmentError) as exc:
        return JSONResponse({"detail": str(exc)}, status_code=422)
    return {
        "target": body.target,
        "descriptions": descriptions,
        "method": body.method,
        "listener": body.listener if body.method == "exact" else "literal",
        "model_version": served.version,
    }
