"""Task assignment: once per player, fewest human answers first, then largest disagreement."""

from __future__ import annotations

import uuid

import numpy as np

from annotation_db.queries import NewSelection, add_selections, create_player
from annotation_db.session import transaction
from backend.services.assignment import next_task
from backend.services.bootstrap import Services


def _human_answers(services: Services, answers: dict[int, tuple[str, ...]]) -> None:
    with transaction(services.factory) as session:
        create_player(session, "h1", "human", str(uuid.uuid4()))
        add_selections(
            session,
            [
                NewSelection("h1", t, "selected", sel, str(uuid.uuid4()))
                for t, sel in answers.items()
            ],
        )


def _next(services: Services, player: str, per_task: int = 1, gold: float = 0.0):
    return next_task(
        services.factory,
        services.catalog,
        services.registry,
        services.disagreement,
        player,
        per_task,
        gold,
    )


def test_fewest_human_answers_first(services: Services) -> None:
    tasks = sorted(services.catalog.tasks)
    answered = {t: (services.catalog.tasks[t].gold_answer or ("a",)) for t in tasks[:-1]}
    _human_answers(services, answered)
    task, done = _next(services, "someone-new")
    assert task is not None and task.id == tasks[-1] and done == 0


def test_then_largest_disagreement_with_the_model(services: Services) -> None:
    served = services.registry.current
    assert served is not None
    answers = {}
    for task in services.catalog.tasks.values():
        env = services.catalog.environments[task.environment_id].environment
        p = served.model.predict_proba(env, task.symbols)
        answers[task.id] = (env.object_ids[int(np.argmax(p))],)  # agree with the model
    contrary = sorted(services.catalog.tasks)[5]
    task = services.catalog.tasks[contrary]
    env = services.catalog.environments[task.environment_id].environment
    p = served.model.predict_proba(env, task.symbols)
    answers[contrary] = (env.object_ids[int(np.argmin(p))],)  # the model's least likely
    _human_answers(services, answers)
    chosen, _ = _next(services, "someone-new")
    assert chosen is not None and chosen.id == contrary


def test_gold_share_one_serves_gold_tasks(services: Services) -> None:
    task, _ = _next(services, "gold-player", per_task=10, gold=1.0)
    assert task is not None and task.is_gold
    plain, _ = _next(services, "gold-player", per_task=10, gold=0.0)
    assert plain is not None


def test_disagreement_is_recomputed_on_a_new_model_and_at_most_every_max_age(
    services: Services,
) -> None:
    from backend.services.assignment import DisagreementCache
    from backend.services.registry import ServedModel

    cache = DisagreementCache(max_age=3600)
    with services.factory() as session:
        first = cache.scores(session, services.catalog, services.registry, n_human=0)
        task_id = sorted(services.catalog.tasks)[0]
        _human_answers(services, {task_id: ("a",)})
        assert cache.scores(session, services.catalog, services.registry, n_human=1) is first
        served = services.registry.current
        assert served is not None
        services.registry.swap(ServedModel("another-version", served.model))
        fresh = cache.scores(session, services.catalog, services.registry, n_human=1)
    assert fresh is not first and task_id in fresh
