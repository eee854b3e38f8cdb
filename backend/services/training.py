"""Retraining: store data -> ``IdentificationModel().fit`` -> cross-validation -> swap.

Jobs run one at a time on a background thread; their progress is a row in ``retrain_jobs``. A
failed job leaves the previous model active and serving.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from datetime import timedelta
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.models import ModelVersion, RetrainJob, utcnow
from annotation_db.queries import activate_model_version, update_job
from annotation_db.session import transaction
from annotation_db.training import TrainingSnapshot, training_snapshot
from backend.identification.dataset import Dataset
from backend.identification.evaluation import table_one
from backend.identification.model import IdentificationModel
from backend.services.registry import ModelRegistry, ServedModel

log = logging.getLogger(__name__)
Progress = Callable[[float, str], None]
INTERRUPTED = "interrupted: its server stopped while training; start a new retrain"
#: How often each process's worker looks for queued jobs (queued locally: at once).
POLL_SECONDS = 2.0
#: A running job's process touches its row this often, even between progress reports.
HEARTBEAT_SECONDS = 5.0
#: A running job not updated for this long belongs to a server that died.
STALE_AFTER_SECONDS = 30.0


def cross_validation_metrics(dataset: Dataset) -> dict[str, Any]:
    """Leave-one-environment-out and leave-one-category-out results in the Table I layout."""
    try:
        table = table_one(dataset)
    except ValueError as exc:  # e.g. a single environment: nothing to hold out
        return {"cross_validation": None, "cross_validation_error": str(exc)}
    table.pop("protocols", None)  # the full per-protocol copies would double the row size
    average = table.get("average", {})
    return {
        "t_lklh": average.get("t_lklh"),
        "kl": average.get("kl"),
        "top1": average.get("top1"),
        "cross_validation": table,
    }


def _no_progress(_fraction: float, _message: str) -> None:
    pass


def train_and_store(
    factory: sessionmaker[Session],
    include_synthetic: bool,
    progress: Progress = _no_progress,
) -> ServedModel:
    """Train on the store's data, store the new version as the only active one, return it."""
    progress(0.05, "reading the training data")
    with factory() as session:
        snapshot = training_snapshot(session, include_synthetic)
    if len(snapshot.dataset) == 0:
        raise ValueError(
            "no identifications to train on: collect human selections or include the synthetic seed"
        )
    progress(0.2, f"fitting on {len(snapshot.dataset)} identifications")
    model = IdentificationModel().fit(snapshot.dataset)
    progress(0.5, "cross-validating")
    metrics = {
        "training_loss": float(model.training_loss_),
        "converged": bool(model.converged_),
        "fit_seconds": float(model.fit_seconds_),
        **cross_validation_metrics(snapshot.dataset),
    }
    progress(0.9, "storing the new version")
    return _store_version(factory, model, snapshot, include_synthetic, metrics)


def _store_version(
    factory: sessionmaker[Session],
    model: IdentificationModel,
    snapshot: TrainingSnapshot,
    include_synthetic: bool,
    metrics: dict[str, Any],
) -> ServedModel:
    with transaction(factory) as session:
        row = ModelVersion(
            version=f"pending-{model.version_}",
            parameters=model.to_dict(),
            training_hash=snapshot.sha256,
            training_selection_ids=list(snapshot.selection_ids),
            n_identifications=len(snapshot.dataset),
            include_synthetic=include_synthetic,
            metrics=metrics,
            active=False,
        )
        session.add(row)
        session.flush()
        # The row id makes every training run a distinct version, even on identical data.
        row.version = f"v{row.id}-{model.version_[:8]}"
        session.flush()
        activate_model_version(session, row.id)
        return ServedModel(row.version, model)


class Retrainer:
    """Runs retrain jobs from the ``retrain_jobs`` table, one at a time, on a daemon thread.

    Any process may queue a job (a row); every process's worker polls for queued jobs and claims
    one with a conditional UPDATE (``... WHERE state = 'queued'``), so with several replicas on
    one database exactly one of them runs each job; the others load the new version through
    :meth:`ModelRegistry.load_active`.
    """

    def __init__(
        self,
        factory: sessionmaker[Session],
        registry: ModelRegistry,
        auto_every: int = 0,
        poll_seconds: float = POLL_SECONDS,
    ) -> None:
        self._factory = factory
        self._registry = registry
        self._auto_every = auto_every
        self._poll_seconds = poll_seconds
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._lock = threading.Lock()
        self._worker: threading.Thread | None = None
        self._new_selections = 0

    def fail_interrupted_jobs(self, stale_after: float = STALE_AFTER_SECONDS) -> int:
        """Mark running jobs not updated for ``stale_after`` seconds failed (their server died)."""
        cutoff = utcnow() - timedelta(seconds=stale_after)
        with transaction(self._factory) as session:
            result = session.execute(
                update(RetrainJob)
                .where(RetrainJob.state == "running", RetrainJob.updated_at <= cutoff)
                .values(state="failed", message=INTERRUPTED, updated_at=utcnow())
            )
            return int(result.rowcount or 0)  # type: ignore[attr-defined]

    def submit(self, include_synthetic: bool) -> int:
        """Queue a retrain; returns its job id at once."""
        with transaction(self._factory) as session:
            job = RetrainJob(state="queued", include_synthetic=include_synthetic, message="queued")
            session.add(job)
            session.flush()
            job_id = job.id
        self.start()
        self._wake.set()
        return job_id

    def job(self, job_id: int) -> RetrainJob | None:
        """The job row, if it exists."""
        with self._factory() as session:
            return session.scalar(select(RetrainJob).where(RetrainJob.id == job_id))

    def selection_added(self) -> int | None:
        """Count a new human selection; queues a retrain every ``auto_every`` of them."""
        if self._auto_every <= 0:
            return None
        with self._lock:
            self._new_selections += 1
            due = self._new_selections >= self._auto_every
            if due:
                self._new_selections = 0
        return self.submit(include_synthetic=True) if due else None

    def wait_idle(self, timeout: float = 60.0) -> bool:
        """Block until no job is queued or running (for tests and shutdown)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._factory() as session:
                busy = session.scalar(
                    select(func.count())
                    .select_from(RetrainJob)
                    .where(RetrainJob.state.in_(("queued", "running")))
                )
            if not busy:
                return True
            time.sleep(0.05)
        return False

    def start(self) -> None:
        """Start the worker thread (idempotent; not after :meth:`stop`)."""
        with self._lock:
            if self._stopping.is_set():
                return
            if self._worker is None or not self._worker.is_alive():
                self._worker = threading.Thread(target=self._work, name="retrainer", daemon=True)
                self._worker.start()

    def stop(self, timeout: float = 30.0) -> None:
        """Let a running job finish, then stop the worker (queued jobs stay for the next start)."""
        self._stopping.set()
        self._wake.set()
        with self._lock:
            worker = self._worker
        if worker is not None and worker is not threading.current_thread():
            worker.join(timeout)

    def _claim(self) -> RetrainJob | None:
        """The oldest queued job, now marked running by this process, if any."""
        with transaction(self._factory) as session:
            job_id = session.scalar(
                select(RetrainJob.id).where(RetrainJob.state == "queued").order_by(RetrainJob.id)
            )
            if job_id is None:
                return None
            claimed = session.execute(
                update(RetrainJob)
                .where(RetrainJob.id == job_id, RetrainJob.state == "queued")
                .values(state="running", progress=0.0, message="starting", updated_at=utcnow())
            )
            if claimed.rowcount != 1:  # type: ignore[attr-defined]
                return None  # another process took it first
        return self.job(job_id)

    def _work(self) -> None:
        while not self._stopping.is_set():
            self._wake.wait(self._poll_seconds)
            self._wake.clear()
            if self._stopping.is_set():
                return
            try:
                while not self._stopping.is_set() and (job := self._claim()) is not None:
                    self._run(job)
                self.fail_interrupted_jobs()
            except Exception:  # the database may be briefly unavailable: try again later
                log.exception("the retrain worker failed to read the job queue")

    def _progress(self, job_id: int) -> Progress:
        def report(fraction: float, message: str) -> None:
            with transaction(self._factory) as session:
                update_job(session, job_id, progress=fraction, message=message)

        return report

    def _heartbeat(self, job_id: int, done: threading.Event) -> None:
        """Touch the running job's row until ``done``, so other processes see it is alive."""
        while not done.wait(HEARTBEAT_SECONDS):
            try:
                with transaction(self._factory) as session:
                    update_job(session, job_id)
            except Exception:  # a missed beat is harmless; the next one may get through
                log.warning("retrain job %s: heartbeat failed", job_id, exc_info=True)

    def _run(self, job: RetrainJob) -> None:
        done = threading.Event()
        beat = threading.Thread(target=self._heartbeat, args=(job.id, done), daemon=True)
        beat.start()
        try:
            served = train_and_store(self._factory, job.include_synthetic, self._progress(job.id))
        except Exception as exc:  # a failed retrain must never take the server down
            log.exception("retrain job %s failed", job.id)
            with transaction(self._factory) as session:
                update_job(session, job.id, state="failed", message=f"retraining failed: {exc}")
            return
        finally:
            done.set()
            beat.join()
        self._registry.swap(served)
        with transaction(self._factory) as session:
            update_job(
                session,
                job.id,
                state="done",
                progress=1.0,
                message=f"model {served.version} is active",
                model_version=served.version,
            )
