"""The active model outside the server (CLI, robot demo): read from the store, verified on load."""

from __future__ import annotations

from backend.identification.model import IdentificationModel
from backend.settings import Settings, get_settings

NO_ACTIVE_MODEL = (
    "the store at {url} has no active model yet; start `deixis serve` once (it seeds the "
    "database and trains the first model) or pass a model file"
)


class NoActiveModelError(LookupError):
    """The store has no active model version."""


def current_model(settings: Settings | None = None) -> tuple[str, IdentificationModel]:
    """The active model version's name and the model (its JSON checksum verified)."""
    from annotation_db.migrate import upgrade
    from annotation_db.queries import active_model_version
    from annotation_db.session import make_engine, make_session_factory

    settings = settings or get_settings()
    engine = make_engine(settings.resolved_database_url)
    try:
        upgrade(engine)
        with make_session_factory(engine)() as session:
            row = active_model_version(session)
            if row is None:
                raise NoActiveModelError(NO_ACTIVE_MODEL.format(url=settings.resolved_database_url))
            return row.version, IdentificationModel.from_dict(row.parameters)
    finally:
        engine.dispose()
