"""``GET /health``: liveness and the serving model's version."""

from __future__ import annotations

from fastapi import APIRouter, Request

from backend.api.schemas import Health

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health)
async def health(request: Request) -> Health:
    """The server is up; names the model version serving /identify."""
    return Health(model_version=request.app.state.services.registry.version)
