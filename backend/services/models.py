"""The active model outside the server (CLI, robot demo): read from the store, verified on load.

On a fresh install with no store yet, the model trained on the synthetic seed data stands in
(trained once and cached as ``<data_dir>/seed/model-<seed hash>-<model code hash>.json``), so
``deixis identify`` and ``deixis demo`` work before ``deixis serve`` has ever run. The seed data
holds plain and relational descriptions, so this model has the relation parameters
(``red left_of blue``, ``yellow on green``).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from sqlalchemy.engine import make_url

from backend.identification.model import IdentificationModel, ModelFileError
from backend.settings import Settings, get_settings

NO_ACTIVE_MODEL = (
    "the store at {url} has no active model yet; start `deixis serve` once (it seeds the "
    "database and trains the first model) or pass a model file"
)
SEED_VERSION_PREFIX = "seed-"


class NoActiveModelError(LookupError):
    """The store has no active model version."""


def current_model(settings: Settings | None = None) -> tuple[str, IdentificationModel]:
    """The active model version's name and the model (its JSON checksum verified).

    Falls back to the seed model when the store has none and the seed source is the simulator.
    """
    settings = settings or get_settings()
    stored = _stored_active_model(settings) if _store_exists(settings) else None
    if stored is not None:
        return stored
    if settings.seed_source in ("sim", "auto"):
        model = seed_model(settings.data_dir)
        return SEED_VERSION_PREFIX + model.version_, model
    raise NoActiveModelError(NO_ACTIVE_MODEL.format(url=settings.resolved_database_url))


def _store_exists(settings: Settings) -> bool:
    url = make_url(settings.resolved_database_url)
    if url.get_backend_name() != "sqlite":
        return True
    return url.database is not None and Path(url.database).is_file()  # never create it here


def _stored_active_model(settings: Settings) -> tuple[str, IdentificationModel] | None:
    from annotation_db.migrate import upgrade
    from annotation_db.queries import active_model_version
    from annotation_db.session import make_engine, make_session_factory

    engine = make_engine(settings.resolved_database_url)
    try:
        upgrade(engine)
        with make_session_factory(engine)() as session:
            row = active_model_version(session)
            if row is None:
                return None
            return row.version, IdentificationModel.from_dict(row.parameters)
    finally:
        engine.dispose()


#: The code and data a fitted model depends on besides its training data.
_MODEL_CODE = (
    "model.py", "relations.py", "features.py", "dataset.py", "lexicon.py", "lexicon.toml"
)


def _model_code_hash() -> str:
    """SHA-256 of the identification code the seed model is fitted with (a change refits it)."""
    folder = Path(__file__).resolve().parents[1] / "identification"
    digest = hashlib.sha256()
    for name in _MODEL_CODE:
        digest.update(name.encode())
        digest.update((folder / name).read_bytes())
    return digest.hexdigest()


def seed_model(data_dir: Path, progress: bool = True) -> IdentificationModel:
    """The default model fitted to the synthetic seed dataset (plain and relational), cached per
    seed content hash and per version of the model's code."""
    from sim.seed import content_hash, load_seed_dataset, seed_dir

    path = seed_dir(data_dir) / f"model-{content_hash()[:12]}-{_model_code_hash()[:8]}.json"
    if path.is_file():
        try:
            return IdentificationModel.load(path)
        except ModelFileError:
            pass  # corrupted or from another code version: retrain below
    model = IdentificationModel().fit(load_seed_dataset(data_dir, progress=progress))
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(f".{os.getpid()}.tmp")
    model.save(partial)
    os.replace(partial, path)
    return model
