"""Start-up, admin token, model registry swaps, retraining (manual, automatic, failing)."""

from __future__ import annotations

import os
import shutil
import stat
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from annotation_db.queries import environment_image
from backend.identification.lexicon import load_lexicon
from backend.services.admin_token import ensure_admin_token, token_matches
from backend.services.bootstrap import Services, start_services
from backend.services.identify import segment_2d
from backend.services.registry import ModelRegistry, ServedModel
from backend.services.training import Retrainer
from backend.settings import Settings


def test_first_start_seeds_trains_and_prints_the_admin_token_once(tmp_path: Path) -> None:
    said: list[str] = []
    settings = Settings(data_dir=tmp_path, seed_source="fixture")
    services = start_services(settings, say=said.append)
    services.close()
    token_lines = [line for line in said if "admin token" in line]
    assert len(token_lines) == 1 and services.admin_token in token_lines[0]
    assert any("seeding" in line for line in said)
    assert services.registry.version is not None
    assert stat.S_IMODE(os.stat(tmp_path / "admin_token").st_mode) == 0o600
    again: list[str] = []
    restarted = start_services(settings, say=again.append)
    restarted.close()
    assert restarted.admin_token == services.admin_token
    assert restarted.registry.version == services.registry.version
    assert not any("admin token" in line or "seeding" in line for line in again)


def test_admin_token_from_settings_is_not_written(tmp_path: Path) -> None:
    token, generated = ensure_admin_token(Settings(data_dir=tmp_path, admin_token="given-token"))
    assert (token, generated) == ("given-token", False)
    assert not (tmp_path / "admin_token").exists()
    assert token_matches("given-token", token) and not token_matches("given-tokeN", token)


def test_swaps_are_atomic_for_readers(services: Services) -> None:
    served = services.registry.current
    assert served is not None
    registry = ModelRegistry()
    models = [ServedModel(f"v{i}", served.model) for i in range(4)]
    registry.swap(models[0])
    seen: set[str] = set()
    stop = threading.Event()

    def read() -> None:
        while not stop.is_set():
            current = registry.current
            assert current is not None and current in models
            seen.add(current.version)

    reader = threading.Thread(target=read)
    reader.start()
    for model in models * 50:
        registry.swap(model)
    stop.set()
    reader.join()
    assert seen <= {m.version for m in models}


def test_auto_retrain_every_n_selections(services: Services) -> None:
    before = services.registry.version
    retrainer = Retrainer(services.factory, services.registry, auto_every=2)
    assert retrainer.selection_added() is None
    job_id = retrainer.selection_added()
    assert job_id is not None
    assert retrainer.wait_idle(60)
    retrainer.stop()
    job = retrainer.job(job_id)
    assert job is not None and job.state == "done"
    assert services.registry.version == job.model_version != before


def test_identify_keeps_working_during_retrains(services: Services) -> None:
    env = services.catalog.environments["fx1"].environment
    failures: list[Exception] = []
    versions: set[str] = set()
    stop = threading.Event()

    def identify() -> None:
        while not stop.is_set():
            served = services.registry.current
            try:
                assert served is not None
                p = served.model.predict_proba(env, ("left",))
                assert np.isclose(p.sum(), 1.0)
                versions.add(served.version)
            except Exception as exc:
                failures.append(exc)

    readers = [threading.Thread(target=identify) for _ in range(2)]
    for r in readers:
        r.start()
    for _ in range(3):
        services.retrainer.submit(include_synthetic=True)
    assert services.retrainer.wait_idle(120)
    stop.set()
    for r in readers:
        r.join()
    assert failures == []
    assert len(versions) >= 2


def test_current_model_reads_the_active_version(services: Services, tmp_path: Path) -> None:
    from backend.services.models import NoActiveModelError, current_model

    version, model = current_model(services.settings)
    assert version == services.registry.version
    env = services.catalog.environments["fx1"].environment
    served = services.registry.current
    assert served is not None
    np.testing.assert_allclose(
        model.predict_proba(env, ("red",)), served.model.predict_proba(env, ("red",))
    )
    empty = Settings(data_dir=tmp_path / "empty", seed_source="none")
    with pytest.raises(NoActiveModelError, match="no active model"):
        current_model(empty)


@pytest.mark.slow
def test_sim_seed_stores_the_paper_and_relational_environments_and_a_relational_model(
    tmp_path: Path, seed_data_dir: Path
) -> None:
    shutil.copytree(seed_data_dir, tmp_path, dirs_exist_ok=True)  # the seed cache, built once
    services = start_services(Settings(data_dir=tmp_path, seed_source="sim"), say=lambda _m: None)
    try:
        envs = services.catalog.environments
        assert len(envs) == 28 and {"e1_1", "e5_2", "r1", "r6"} <= set(envs)
        assert {envs[f"r{k}"].category for k in range(1, 7)} == {6}
        relations = set(load_lexicon().relations)
        relational_tasks = [
            t for t in services.catalog.tasks.values() if relations & set(t.symbols)
        ]
        assert len(relational_tasks) == 52
        assert {t.environment_id for t in relational_tasks} == {f"r{k}" for k in range(1, 7)}
        with services.factory() as session:
            from annotation_db.queries import count_selections

            assert count_selections(session, synthetic=True) == 6600 + 520
        assert all(len(outline) >= 3 for e in envs.values() for _, outline in e.outlines)
        first = services.registry.current
        assert first is not None and set(first.model.relation_coef_) == relations
        assert any(t.is_gold for t in services.catalog.tasks.values())
        _check_2d_fallback_on_paper_environments(services)
        # Retraining keeps relations: tests/api/routes/test_identify_relational.py
    finally:
        services.close()


def _check_2d_fallback_on_paper_environments(services: Services) -> None:
    right_count = 0
    paper = {k: v for k, v in services.catalog.environments.items() if v.category != 6}
    assert len(paper) == 22
    with services.factory() as session:
        for env_id, info in paper.items():
            png = environment_image(session, env_id)
            assert png is not None
            decoded = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
            assert decoded is not None
            image = cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB)
            right_count += len(segment_2d(image)) == len(info.object_ids)
    assert right_count >= 20  # the 2D fallback of /identify: touching blocks may merge


def test_two_replicas_run_each_queued_job_exactly_once(services: Services) -> None:
    from sqlalchemy import func, select

    from annotation_db.models import ModelVersion, RetrainJob

    with services.factory() as session:
        versions_before = session.scalar(select(func.count()).select_from(ModelVersion))
    other = Retrainer(services.factory, ModelRegistry(), poll_seconds=0.05)
    other.start()
    jobs = [services.retrainer.submit(include_synthetic=True) for _ in range(4)]
    assert services.retrainer.wait_idle(120)
    other.stop()
    with services.factory() as session:
        states = session.scalars(select(RetrainJob.state).where(RetrainJob.id.in_(jobs))).all()
        versions_after = session.scalar(select(func.count()).select_from(ModelVersion))
    assert states == ["done"] * 4
    assert versions_after == versions_before + 4


def test_a_running_job_of_a_dead_server_is_failed(services: Services) -> None:
    from annotation_db.models import RetrainJob
    from annotation_db.session import transaction

    with transaction(services.factory) as session:
        job = RetrainJob(state="running", include_synthetic=True, message="fitting")
        session.add(job)
        session.flush()
        job_id = job.id
    assert services.retrainer.fail_interrupted_jobs(stale_after=3600) == 0
    assert services.retrainer.fail_interrupted_jobs(stale_after=0) == 1
    failed = services.retrainer.job(job_id)
    assert failed is not None and failed.state == "failed" and "interrupted" in failed.message


def test_a_long_retrain_keeps_its_job_alive_so_no_process_fails_it(
    services: Services, monkeypatch: pytest.MonkeyPatch
) -> None:
    import backend.services.training as training

    real_training = training.train_and_store
    trained, release = threading.Event(), threading.Event()

    def slow_to_finish(*args: object, **kwargs: object) -> ServedModel:
        served = real_training(*args, **kwargs)  # type: ignore[arg-type]
        trained.set()
        release.wait(10)  # a long step with no progress report
        return served

    monkeypatch.setattr(training, "train_and_store", slow_to_finish)
    monkeypatch.setattr(training, "HEARTBEAT_SECONDS", 0.05)
    job_id = services.retrainer.submit(include_synthetic=True)
    assert trained.wait(60)
    threading.Event().wait(0.6)  # longer than the staleness below, without a progress report
    other_process = Retrainer(services.factory, ModelRegistry())
    assert other_process.fail_interrupted_jobs(stale_after=0.3) == 0
    running = services.retrainer.job(job_id)
    assert running is not None and running.state == "running"
    release.set()
    assert services.retrainer.wait_idle(60)
    done = services.retrainer.job(job_id)
    assert done is not None and done.state == "done"


def test_a_tampered_active_version_is_refused_and_the_newest_intact_one_serves(
    services: Services, tmp_path: Path
) -> None:
    from sqlalchemy import select, update

    from annotation_db.models import ModelVersion
    from annotation_db.session import transaction
    from backend.identification.model import ModelFileError

    intact = services.registry.version
    first = services.retrainer.submit(include_synthetic=True)
    assert services.retrainer.wait_idle(60)
    newest = services.retrainer.job(first)
    assert newest is not None and newest.model_version is not None
    with transaction(services.factory) as session:  # tamper with the active version's numbers
        query = select(ModelVersion).where(ModelVersion.version == newest.model_version)
        row = session.scalars(query).one()
        parameters = dict(row.parameters)
        symbol = next(iter(parameters["coef"]))
        parameters["coef"] = {**parameters["coef"], symbol: [9.0] * len(parameters["coef"][symbol])}
        session.execute(
            update(ModelVersion).where(ModelVersion.id == row.id).values(parameters=parameters)
        )
    fresh = ModelRegistry()
    said: list[str] = []
    assert fresh.load_active(services.factory, said.append)
    assert fresh.version == intact  # the newest intact version
    assert any(newest.model_version in line and "refused" in line for line in said)
    serving = ModelRegistry()
    serving.swap(ServedModel("serving", services.registry.current.model))  # type: ignore[union-attr]
    with pytest.raises(ModelFileError):
        serving.load_active(services.factory)
    assert serving.version == "serving"
    assert not serving.load_active(services.factory)  # refused once, then left alone
