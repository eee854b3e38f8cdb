"""Start-up: migrate the store, seed it on first start, train the first model, load the caches.

:func:`start_services` returns the :class:`Services` the API uses; it is the only place that
wires the store, the model registry and the retrainer together.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from sqlalchemy import Engine
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.migrate import upgrade
from annotation_db.queries import count_selections, environment_count
from annotation_db.session import make_engine, make_session_factory
from annotation_db.writer import SelectionWriter
from backend.services.admin_token import ensure_admin_token, token_path
from backend.services.assignment import DisagreementCache
from backend.services.catalog import Catalog
from backend.services.registry import ModelRegistry
from backend.services.seeding import bundle_for, seed_store
from backend.services.training import Retrainer, train_and_store
from backend.settings import Settings

Say = Callable[[str], None]


@dataclass
class Services:
    """Everything a running backend holds: store, caches, model registry, retrainer."""

    settings: Settings
    engine: Engine
    factory: sessionmaker[Session]
    catalog: Catalog
    registry: ModelRegistry
    retrainer: Retrainer
    disagreement: DisagreementCache
    admin_token: str
    writer: SelectionWriter

    def reload_catalog(self) -> None:
        """Re-read environments and tasks (after seeding or an import)."""
        self.catalog = Catalog.load(self.factory)

    def close(self) -> None:
        """Store queued submits, let a running retrain finish, release the connections."""
        self.writer.close()
        self.retrainer.stop()
        self.engine.dispose()


def _seed_if_empty(factory: sessionmaker[Session], settings: Settings, say: Say) -> None:
    with factory() as session:
        if environment_count(session) > 0:
            return
    bundle = bundle_for(settings.seed_source, settings.data_dir)
    if bundle is None:
        say("the database is empty and seeding is off (DEIXIS_SEED_SOURCE=none)")
        return
    say(f"first start: seeding the database from the {settings.seed_source!r} source ...")
    try:
        seed_store(factory, bundle, progress=lambda m: say(f"  {m}"))
    except IntegrityError:
        with factory() as session:
            if environment_count(session) == 0:
                raise  # a real error in the seed data, not a race
        say("  another process seeded the database first; using its data")


def _ensure_model(factory: sessionmaker[Session], registry: ModelRegistry, say: Say) -> None:
    if registry.load_active(factory, say) or registry.current is not None:
        return
    with factory() as session:
        if count_selections(session) == 0:
            say("no identifications yet: /identify answers once a model is trained")
            return
    say("training the first model on the seed data ...")
    served = train_and_store(factory, include_synthetic=True)
    registry.swap(served)
    say(f"  model {served.version} is active")


def start_services(settings: Settings, say: Say = print) -> Services:
    """Migrate (``alembic upgrade head``), seed on first start, load or train the model."""
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    engine = make_engine(settings.resolved_database_url)
    upgrade(engine)
    factory = make_session_factory(engine)
    _seed_if_empty(factory, settings, say)
    registry = ModelRegistry()
    retrainer = Retrainer(factory, registry, settings.auto_retrain_every)
    retrainer.fail_interrupted_jobs()
    retrainer.start()  # also runs jobs queued by other processes or before a restart
    _ensure_model(factory, registry, say)
    token, generated = ensure_admin_token(settings)
    if generated:
        say(f"admin token (shown once; kept in {token_path(settings)}): {token}")
    return Services(
        settings=settings,
        engine=engine,
        factory=factory,
        catalog=Catalog.load(factory),
        registry=registry,
        retrainer=retrainer,
        disagreement=DisagreementCache(),
        admin_token=token,
        writer=SelectionWriter(factory),
    )
