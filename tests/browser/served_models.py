"""Serve a plain or a relational model on a test store, whatever the seed trained first.

The model is fitted (the real ``IdentificationModel.fit``) on the store's own environments and
synthetic answers; the relational one adds simulated relational identifications
(``backend.identification.synthetic``) so that it has parameters for every relation. It is
stored as the active model version, the way a retrain stores one, so the server's registry
loads it through ``ModelRegistry.load_active`` like any new version.
"""

from __future__ import annotations

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.models import ModelVersion
from annotation_db.queries import activate_model_version
from annotation_db.session import transaction
from annotation_db.training import training_snapshot
from backend.identification.dataset import Dataset, Identification
from backend.identification.model import IdentificationModel
from backend.identification.synthetic import (
    RELATIONS,
    random_relational_description,
    relational_selections,
)


def relational_identifications(dataset: Dataset, per_environment: int = 12) -> list[Identification]:
    """Ten simulated annotators' answers to random relational descriptions in every environment."""
    rng = np.random.default_rng(6)
    out: list[Identification] = []
    for env in dataset.environments.values():
        for _ in range(per_environment):
            parts = random_relational_description(rng, env, RELATIONS)
            words = (*parts[0], parts[1], *parts[2])
            for a, chosen in enumerate(relational_selections(rng, env, parts, 10)):
                out.append(Identification(env.name, words, chosen, f"relational-sim{a}", True))
    return out


def fit_model(factory: sessionmaker[Session], relational: bool) -> IdentificationModel:
    """A model fitted on the store's plain answers (only its plain tasks), plus simulated
    relational answers if ``relational``."""
    with factory() as session:
        dataset = training_snapshot(session, include_synthetic=True).dataset
    relations = set(RELATIONS)
    plain = [i for i in dataset.identifications if not relations.intersection(i.description)]
    extra = relational_identifications(dataset) if relational else []
    return IdentificationModel().fit(Dataset(dataset.environments, [*plain, *extra]))


def serve(factory: sessionmaker[Session], model: IdentificationModel, name: str) -> str:
    """Store ``model`` as the only active version (named after ``name``); returns the version."""
    with transaction(factory) as session:
        row = ModelVersion(
            version=f"{name}-{model.version_[:8]}",
            parameters=model.to_dict(),
            training_hash="0" * 64,
            training_selection_ids=[],
            n_identifications=0,
            include_synthetic=True,
            metrics={},
            active=False,
        )
        session.add(row)
        session.flush()
        activate_model_version(session, row.id)
        return row.version
