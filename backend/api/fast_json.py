"""JSON in and out of the hot routes (``POST /identify``, ``POST /api/selections``) with less work.

A route that takes ``request: Request`` and calls :func:`validated_body` validates its body with
the same pydantic model, in one call from the raw bytes (``model_validate_json``), instead of
through FastAPI's per-request dependency solving; its errors are the same
``RequestValidationError`` the app formats for every route. :func:`request_body` documents the
model in the OpenAPI schema as FastAPI would. :func:`encode` writes JSON with msgspec when it is
installed (a dependency of viser), else with the standard library.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from email.message import Message
from typing import Any, TypeVar

from fastapi import Request
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError

Model = TypeVar("Model", bound=BaseModel)

try:
    import msgspec

    encode: Callable[[Any], bytes] = msgspec.json.Encoder().encode
except ImportError:  # pragma: no cover - msgspec comes with viser

    def encode(obj: Any) -> bytes:
        """``obj`` as compact JSON bytes."""
        return json.dumps(obj, separators=(",", ":")).encode()


_MISSING_BODY = [{"type": "missing", "loc": ("body",), "msg": "Field required", "input": None}]


@functools.lru_cache(maxsize=64)
def _is_json(content_type: str) -> bool:
    """Whether ``content_type`` is JSON, as FastAPI decides it (clients send few distinct ones)."""
    message = Message()
    message["content-type"] = content_type
    subtype = message.get_content_subtype()
    return message.get_content_maintype() == "application" and (
        subtype == "json" or subtype.endswith("+json")
    )


def _body_errors(exc: ValidationError) -> list[dict[str, Any]]:
    return [{**e, "loc": ("body", *e["loc"])} for e in exc.errors(include_url=False)]


async def validated_body(request: Request, model: type[Model]) -> Model:
    """The request's JSON body as ``model``; ``RequestValidationError`` (422) when it is not one.

    Like FastAPI: no body is "Field required", a content type other than JSON is not an object.
    """
    raw = await request.body()
    if not raw:
        raise RequestValidationError(_MISSING_BODY)
    content_type = request.headers.get("content-type")
    try:
        if content_type and not _is_json(content_type):
            return model.model_validate(raw)  # bytes are not an object: the same 422 as FastAPI
        return model.model_validate_json(raw)
    except ValidationError as exc:
        raise RequestValidationError(_body_errors(exc)) from None


def request_body(model: type[BaseModel]) -> dict[str, Any]:
    """``openapi_extra`` documenting ``model`` as the required JSON request body."""
    schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
    if "$defs" in schema:
        raise ValueError(f"{model.__name__} nests models; document them as components")
    return {
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": schema}},
        }
    }
