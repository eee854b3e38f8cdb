"""``/api/environments``: the stored environments, their objects' outlines and images."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Path, Response, status

from annotation_db.queries import environment_image
from backend.api import errors
from backend.api.deps import ServicesDep, SessionDep
from backend.api.schemas import EnvironmentOut, EnvironmentSummary, ObjectOutline
from backend.services.catalog import EnvironmentInfo

router = APIRouter(prefix="/api/environments", tags=["environments"])
EnvironmentId = Path(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$")


def image_url(environment_id: str) -> str:
    """Where the environment's PNG is served."""
    return f"/api/environments/{environment_id}/image.png"


def outlines(info: EnvironmentInfo) -> list[ObjectOutline]:
    """The objects of an environment with their outlines."""
    return [ObjectOutline(id=oid, outline=polygon) for oid, polygon in info.outlines]


def _info(services: ServicesDep, environment_id: str) -> EnvironmentInfo:
    info = services.catalog.environments.get(environment_id)
    if info is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, errors.ENVIRONMENT_NOT_FOUND.format(id=environment_id)
        )
    return info


@router.get("", response_model=list[EnvironmentSummary])
def list_environments(services: ServicesDep) -> list[EnvironmentSummary]:
    """Every environment, by id."""
    return [
        EnvironmentSummary(
            id=e.id, category=e.category, n_objects=len(e.object_ids), image_url=image_url(e.id)
        )
        for e in sorted(services.catalog.environments.values(), key=lambda e: e.id)
    ]


@router.get("/{environment_id}", response_model=EnvironmentOut)
def get_environment(services: ServicesDep, environment_id: str = EnvironmentId) -> EnvironmentOut:
    """One environment with its objects' outlines."""
    info = _info(services, environment_id)
    return EnvironmentOut(
        id=info.id,
        category=info.category,
        image_url=image_url(info.id),
        image_width=info.image_width,
        image_height=info.image_height,
        objects=outlines(info),
    )


@router.get(
    "/{environment_id}/image.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
def get_image(
    services: ServicesDep, session: SessionDep, environment_id: str = EnvironmentId
) -> Response:
    """The environment's image (PNG)."""
    _info(services, environment_id)
    data = environment_image(session, environment_id)
    if data is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, errors.ENVIRONMENT_NOT_FOUND.format(id=environment_id)
        )
    return Response(data, media_type="image/png", headers={"Cache-Control": "public, max-age=3600"})
