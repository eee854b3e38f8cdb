"""Generated descriptions become game tasks, so people evaluate the generator (issue 6).

For every object of every stored environment the serving model's best description
(``describe(model, env, target, top_k=1)``, the exact generator) is stored as an identification
task unless its environment already has a task with the same words (per part, any order: the
key of the admin table, ``stats.words_key``). The tasks are not gold; task assignment serves
those with the fewest human answers first, so people answer them soon, and the describe-round
table of the admin page then shows how often they pick the target.
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from annotation_db.queries import task_for_text, tasks_after
from annotation_db.session import transaction
from backend.identification.describe import describe
from backend.identification.lexicon import load_lexicon
from backend.identification.model import IdentificationModel
from backend.services.assignment import sync_new_tasks
from backend.services.catalog import Catalog
from backend.services.descriptions import task_text
from backend.services.stats import words_key


@dataclass(frozen=True)
class GeneratedTask:
    """One object's best generated description, as the task text other tasks use."""

    environment_id: str
    target: str
    text: str


@dataclass(frozen=True)
class GeneratedTasksResult:
    """What one run stored: ``generated`` objects described; of their distinct descriptions
    (per environment), ``added`` became new tasks and ``existing`` already were tasks."""

    generated: int
    added: int
    existing: int


def generated_descriptions(catalog: Catalog, model: IdentificationModel) -> list[GeneratedTask]:
    """The best generated description of every object of every environment, in task text
    (each part's words in lexicon order, a relation's landmark after it)."""
    lexicon = model.lexicon_
    out = []
    for info in catalog.environments.values():
        for target in info.object_ids:
            best = describe(model, info.environment, target, top_k=1)[0]
            text = task_text(lexicon.parse_description(list(best.symbols)), lexicon)
            out.append(GeneratedTask(info.id, target, text))
    return out


def _key(environment_id: str, text: str, relations: set[str]) -> tuple[object, ...]:
    return (environment_id, words_key(text.split(), relations))


def _store_new(
    factory: sessionmaker[Session], wanted: dict[tuple[object, ...], GeneratedTask]
) -> int:
    """In one transaction, a task for every wanted description whose environment has no task
    with its words yet; returns how many were added."""
    relations = set(load_lexicon().relations)
    with transaction(factory) as session:
        known = {_key(env, text, relations) for _, env, text, _, _ in tasks_after(session, 0)}
        new = [g for key, g in wanted.items() if key not in known]
        for g in new:
            task_for_text(session, g.environment_id, g.text)
    return len(new)


def add_generated_tasks(
    factory: sessionmaker[Session], catalog: Catalog, model: IdentificationModel
) -> GeneratedTasksResult:
    """Store the model's generated descriptions that are not tasks yet as tasks (one
    transaction, idempotent) and make them servable in this process at once."""
    generated = generated_descriptions(catalog, model)
    relations = set(load_lexicon().relations)
    wanted = {_key(g.environment_id, g.text, relations): g for g in generated}
    try:
        added = _store_new(factory, wanted)
    except IntegrityError:
        # Another process stored one of the same tasks meanwhile: read them again, once.
        added = _store_new(factory, wanted)
    with factory() as session:
        sync_new_tasks(session, catalog)
    return GeneratedTasksResult(len(generated), added, len(wanted) - added)
