"""The ``sim`` seed source: the 22 paper environments and the 6 relational ones (r1-r6,
category 6) as the head camera sees them (``sim.seed``).

Images, extracted masks and 2D + 3D features come from :func:`sim.seed.seed_observations`, the
660 plain and 52 relational descriptions from :func:`sim.seed.seed_descriptions`, and the 6,600
plain and 520 relational synthetic identifications from :func:`sim.seed.load_seed_dataset`
(built and cached under ``<data_dir>/seed/`` on first use, which renders every scene once).
Relational descriptions are stored as tasks like the plain ones ("red left_of blue"), so the
store's first model, trained on its data, has relation parameters.
"""

from __future__ import annotations

from pathlib import Path

from backend.services.seeding import SeedBundle, SeedEnvironment, SeedIdentification


def load_sim_bundle(data_dir: Path | None = None) -> SeedBundle:
    """The seed environments, their descriptions and the simulated crowd as a seed bundle."""
    from sim.seed import load_seed_dataset, seed_descriptions, seed_observations

    dataset = load_seed_dataset(data_dir, progress=True)
    observations = seed_observations(data_dir, progress=False)
    environments = tuple(
        SeedEnvironment(
            id=o.name,
            category=o.category,
            image_png=o.image_png,
            object_ids=tuple(o.object_ids),
            masks=tuple(o.masks),
            features=o.environment.features,
            feature_names=tuple(o.environment.feature_names),
        )
        for o in observations
    )
    known = {o.name for o in observations}
    descriptions = tuple(
        (env_id, d.text)
        for env_id, items in seed_descriptions().items()
        if env_id in known
        for d in items
    )
    identifications = tuple(
        SeedIdentification(i.environment, " ".join(i.description), i.annotator, tuple(i.selected))
        for i in dataset.identifications
    )
    return SeedBundle(environments, descriptions, identifications)
