"""``/api/admin/*``: statistics, retraining, model versions, export and import, generated tasks
(admin token)."""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, HTTPException, Path, Query, Request, Response, status

from annotation_db.queries import all_model_versions
from backend.api import errors
from backend.api.deps import AdminDep, ServicesDep, SessionDep
from backend.api.schemas import (
    GeneratedTasksOut,
    ImportResultOut,
    ModelVersionOut,
    RetrainJobOut,
    RetrainRequest,
    RetrainStarted,
)
from backend.services.exchange import ImportFormatError, export_csv, export_jsonl, import_jsonl
from backend.services.generated_tasks import add_generated_tasks
from backend.services.stats import admin_stats

router = APIRouter(prefix="/api/admin", tags=["admin"], dependencies=[AdminDep])
SUMMARY_METRICS = ("training_loss", "converged", "fit_seconds", "t_lklh", "kl", "top1")


@router.get("/stats")
def stats(session: SessionDep) -> dict[str, Any]:
    """Counts, gold accuracy, agreement (alpha with MASI, Jaccard), the model's Table I."""
    return admin_stats(session)


@router.post("/retrain", response_model=RetrainStarted, status_code=status.HTTP_202_ACCEPTED)
def retrain(services: ServicesDep, body: RetrainRequest | None = None) -> RetrainStarted:
    """Queue a retrain on the human selections (plus the synthetic seed if asked)."""
    include = body.include_synthetic if body is not None else True
    return RetrainStarted(job_id=services.retrainer.submit(include_synthetic=include))


@router.get("/retrain/{job_id}", response_model=RetrainJobOut)
def retrain_job(services: ServicesDep, job_id: int = Path(ge=1, le=2**31 - 1)) -> RetrainJobOut:
    """A retrain job's state, progress and resulting model version."""
    job = services.retrainer.job(job_id)
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, errors.JOB_NOT_FOUND.format(id=job_id))
    return RetrainJobOut(
        state=job.state,
        progress=job.progress,
        message=job.message,
        model_version=job.model_version,
    )


@router.get("/models", response_model=list[ModelVersionOut])
def models(session: SessionDep) -> list[ModelVersionOut]:
    """Every model version, newest first, with its summary metrics."""
    return [
        ModelVersionOut(
            version=m.version,
            created_at=m.created_at.isoformat(),
            active=m.active,
            n_identifications=m.n_identifications,
            include_synthetic=m.include_synthetic,
            metrics={k: m.metrics.get(k) for k in SUMMARY_METRICS if k in m.metrics},
        )
        for m in all_model_versions(session)
    ]


@router.get("/export", response_class=Response)
def export(services: ServicesDep, format: Literal["jsonl", "csv"] = Query("jsonl")) -> Response:
    """Every selection and human description with annotator ids, as JSON Lines or CSV."""
    if format == "csv":
        body, media = export_csv(services.factory), "text/csv; charset=utf-8"
    else:
        body, media = export_jsonl(services.factory), "application/x-ndjson; charset=utf-8"
    return Response(
        body,
        media_type=media,
        headers={"Content-Disposition": f'attachment; filename="deixis-selections.{format}"'},
    )


async def _upload_text(request: Request) -> str:
    if request.headers.get("content-type", "").startswith("multipart/form-data"):
        form = await request.form()
        upload = form.get("file")
        if upload is None or isinstance(upload, str):
            raise HTTPException(422, errors.IMPORT_EMPTY)
        data = await upload.read()
    else:
        data = await request.body()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise HTTPException(422, errors.IMPORT_NOT_TEXT) from None
    if not text.strip():
        raise HTTPException(422, errors.IMPORT_EMPTY)
    return text


@router.post(
    "/import",
    response_model=ImportResultOut,
    openapi_extra={
        "requestBody": {
            "content": {
                "multipart/form-data": {
                    "schema": {
                        "type": "object",
                        "properties": {"file": {"type": "string", "format": "binary"}},
                    }
                },
                "application/x-ndjson": {"schema": {"type": "string"}},
            }
        }
    },
)
async def import_selections(request: Request, services: ServicesDep) -> ImportResultOut:
    """Import a JSON Lines file as exported (field ``file``, or the raw body): selections and
    human descriptions, all or nothing; lines already stored (same client_id) are skipped."""
    text = await _upload_text(request)
    try:
        result = import_jsonl(services.factory, services.catalog, text)
    except ImportFormatError as exc:
        raise HTTPException(422, str(exc)) from None
    return ImportResultOut(
        imported=result.imported,
        skipped_duplicates=result.skipped_duplicates,
        human_descriptions_imported=result.human_descriptions_imported,
        human_descriptions_skipped=result.human_descriptions_skipped,
    )


@router.post(
    "/generated-tasks",
    response_model=GeneratedTasksOut,
    responses={409: {"description": "no model is trained yet"}},
)
def generated_tasks(services: ServicesDep) -> GeneratedTasksOut:
    """Store the serving model's best description of every object as a task where its
    environment has no task with those words yet (idempotent), so people identify them."""
    served = services.registry.current
    if served is None:
        raise HTTPException(status.HTTP_409_CONFLICT, errors.NO_MODEL)
    result = add_generated_tasks(services.factory, services.catalog, served.model)
    return GeneratedTasksOut(
        generated=result.generated,
        added=result.added,
        existing=result.existing,
        model_version=served.version,
    )
