"""Generated descriptions become tasks: every object's best description, stored once, in task
text, in one transaction, and servable at once."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.masks import encode_mask, mask_outline
from annotation_db.models import EnvironmentRow, Task
from annotation_db.queries import tasks_after
from annotation_db.session import transaction
from backend.identification.describe import describe
from backend.identification.environment import Environment
from backend.identification.lexicon import load_lexicon
from backend.identification.model import IdentificationModel
from backend.identification.synthetic import random_relational_dataset
from backend.services.bootstrap import Services
from backend.services.catalog import Catalog
from backend.services.descriptions import task_text
from backend.services.generated_tasks import add_generated_tasks, generated_descriptions
from backend.services.stats import words_key
from tests.browser.served_models import fit_model

#: Seed of the stored relational environments; the model fitted with them describes some
#: objects relationally (e.g. ``red next_to left``).
RELATIONAL_SEED = 3


def environment_row(env: Environment) -> EnvironmentRow:
    """A stored environment with ``env``'s features; the image and masks (small squares in a
    row) are for display only."""
    height, width = 60, 16 * len(env.object_ids)
    image = cv2.imencode(".png", np.full((height, width, 3), 150, np.uint8))[1].tobytes()
    masks = []
    for i in range(len(env.object_ids)):
        mask = np.zeros((height, width), dtype=bool)
        mask[20:30, 16 * i + 3 : 16 * i + 13] = True
        masks.append(mask)
    return EnvironmentRow(
        id=env.name,
        category=env.category,
        image_png=image,
        image_width=width,
        image_height=height,
        object_ids=list(env.object_ids),
        masks=[encode_mask(m) for m in masks],
        outlines=[mask_outline(m) for m in masks],
        feature_names=list(env.feature_names),
        features=env.features.tolist(),
    )


def store_relational_environments(factory: sessionmaker[Session]) -> list[str]:
    """Store four synthetic environments with stacks (no tasks yet); returns their ids."""
    dataset = random_relational_dataset(np.random.default_rng(RELATIONAL_SEED), 4)
    with transaction(factory) as session:
        for env in dataset.environments.values():
            session.add(environment_row(env))
    return sorted(dataset.environments)


def task_count(factory: sessionmaker[Session]) -> int:
    """Tasks in the store."""
    with factory() as session:
        return session.scalar(select(func.count()).select_from(Task)) or 0


def task_texts(factory: sessionmaker[Session]) -> set[tuple[str, str]]:
    """(environment, description text) of every stored task."""
    with factory() as session:
        return {(env, text) for _, env, text, _, _ in tasks_after(session, 0)}


@pytest.fixture
def relational(services: Services) -> tuple[Catalog, IdentificationModel, list[str]]:
    """The store with the relational environments, its catalogue read again (as a restart
    does), a relational model fitted on it, and the new environments' ids."""
    ids = store_relational_environments(services.factory)
    return Catalog.load(services.factory), fit_model(services.factory, relational=True), ids


def test_every_object_gets_its_best_description_in_task_text(relational) -> None:
    catalog, model, _ = relational
    generated = generated_descriptions(catalog, model)
    objects = [(i.id, o) for i in catalog.environments.values() for o in i.object_ids]
    assert [(g.environment_id, g.target) for g in generated] == objects
    lexicon = model.lexicon_
    for g in generated[:: max(1, len(generated) // 8)]:
        info = catalog.environments[g.environment_id]
        best = describe(model, info.environment, g.target, top_k=1)[0]
        assert g.text == task_text(lexicon.parse_description(list(best.symbols)), lexicon)


def test_new_descriptions_become_tasks_once(services: Services, relational) -> None:
    catalog, model, ids = relational
    before, texts_before = task_count(services.factory), task_texts(services.factory)
    first = add_generated_tasks(services.factory, catalog, model)
    generated = generated_descriptions(catalog, model)
    new_environments = {(g.environment_id, g.text) for g in generated if g.environment_id in ids}
    assert first.generated == len(generated)
    assert first.added >= len(new_environments) > 0  # those environments had no tasks at all
    assert task_count(services.factory) == before + first.added
    # Served now, matched by words per part (the seed's 'green right' is 'right green').
    relations = set(load_lexicon().relations)
    served = {(t.environment_id, words_key(t.symbols, relations)) for t in catalog.tasks.values()}
    assert {(g.environment_id, words_key(g.text.split(), relations)) for g in generated} <= served
    with services.factory() as session:
        made = session.scalars(select(Task).where(Task.environment_id.in_(ids))).all()
        assert made and not any(t.is_gold for t in made)
    # No new task repeats the words of a task the store had (in any order per part).
    added = task_texts(services.factory) - texts_before
    assert len(added) == first.added
    keys_before = {(env, words_key(text.split(), relations)) for env, text in texts_before}
    assert not {(env, words_key(text.split(), relations)) for env, text in added} & keys_before
    again = add_generated_tasks(services.factory, Catalog.load(services.factory), model)
    assert (again.generated, again.added) == (first.generated, 0)
    assert again.existing == first.added + first.existing
    assert task_count(services.factory) == before + first.added


def test_a_relational_description_keeps_its_landmark_after_the_relation(relational) -> None:
    catalog, model, _ = relational
    lexicon = load_lexicon()
    relational_texts = [
        g.text for g in generated_descriptions(catalog, model)
        if lexicon.parse_description(g.text).is_relational
    ]
    assert relational_texts, "the stacked environments should have a relational description"
    for text in relational_texts:
        words = text.split()
        parsed = lexicon.parse_description(words)
        assert parsed.relation is not None
        at = words.index(parsed.relation)
        assert words[at + 1 :] == sorted(parsed.landmark, key=lexicon.index)
        assert words[:at] == sorted(parsed.referent, key=lexicon.index)


def test_a_failing_store_adds_no_task(services: Services, relational) -> None:
    catalog, model, ids = relational
    # An environment the catalogue knows but the store does not: its task breaks the foreign
    # key after the other environments' tasks were written, so none of them may stay.
    ghost = catalog.environments[ids[0]]
    catalog.environments["ghost"] = type(ghost)(
        "ghost", ghost.category, ghost.environment, ghost.image_width, ghost.image_height,
        ghost.outlines,
    )
    before = task_count(services.factory)
    with pytest.raises(IntegrityError):
        add_generated_tasks(services.factory, catalog, model)
    assert task_count(services.factory) == before
