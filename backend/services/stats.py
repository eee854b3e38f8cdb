"""Admin statistics: counts, per-player gold accuracy, agreement, the model's Table I."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from annotation_db.models import Player
from annotation_db.queries import (
    active_model_version,
    all_human_descriptions,
    current_selections,
    description_counts,
    gold_accuracy_per_player,
)
from backend.identification.describe import describe
from backend.identification.lexicon import load_lexicon
from backend.identification.model import IdentificationModel
from backend.services.agreement import Answer, krippendorff_alpha, mean_pairwise_jaccard
from backend.services.catalog import Catalog


def _agreement(session: Session, synthetic: bool) -> dict[str, Any]:
    units: dict[int, list[Answer]] = defaultdict(list)
    for s in current_selections(session, synthetic=synthetic):
        units[s.task_id].append(frozenset(s.selected))
    alpha = krippendorff_alpha(units)
    per_unit: dict[Any, float | None] = alpha["per_unit"]  # type: ignore[assignment]
    jaccards = {u: mean_pairwise_jaccard(a) for u, a in units.items()}
    known = [j for j in jaccards.values() if j is not None]
    return {
        "alpha": alpha["overall"],
        "jaccard": sum(known) / len(known) if known else None,
        "per_task": {
            u: {"n": len(units[u]), "alpha": per_unit.get(u), "jaccard": jaccards[u]} for u in units
        },
    }


def _per_environment(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    totals: dict[str, dict[str, Any]] = {}
    for row in rows:
        env = totals.setdefault(
            row["environment_id"],
            {"environment_id": row["environment_id"], "tasks": 0, "human": 0, "synthetic": 0},
        )
        env["tasks"] += 1
        env["human"] += row["human"]
        env["synthetic"] += row["synthetic"]
    return [totals[k] for k in sorted(totals)]


def admin_stats(session: Session) -> dict[str, Any]:
    """Everything the admin page shows (agreement over human answers, and over the seed)."""
    rows = description_counts(session)
    human = _agreement(session, synthetic=False)
    synthetic = _agreement(session, synthetic=True)
    for row in rows:
        h = human["per_task"].get(row["task_id"], {})
        s = synthetic["per_task"].get(row["task_id"], {})
        row.update(
            alpha=h.get("alpha"),
            jaccard=h.get("jaccard"),
            synthetic_alpha=s.get("alpha"),
            synthetic_jaccard=s.get("jaccard"),
        )
    n_players = session.scalar(
        select(func.count()).select_from(Player).where(Player.synthetic.is_(False))
    )
    model = active_model_version(session)
    metrics = model.metrics if model is not None else {}
    return {
        "totals": {
            "selections": sum(r["human"] for r in rows),
            "synthetic_selections": sum(r["synthetic"] for r in rows),
            "skips": sum(r["skips"] for r in rows),
            "players": int(n_players or 0),
            "tasks": len(rows),
        },
        "agreement": {"alpha": human["alpha"], "jaccard": human["jaccard"]},
        "synthetic_agreement": {"alpha": synthetic["alpha"], "jaccard": synthetic["jaccard"]},
        "environments": _per_environment(rows),
        "descriptions": rows,
        "players": gold_accuracy_per_player(session),
        "model_version": model.version if model is not None else None,
        "cross_validation": metrics.get("cross_validation"),
    }


def _success(
    answers: list[tuple[str, frozenset[str]]], target: str, author: str | None = None
) -> dict[str, Any]:
    """How many people (not the author) identified the description, and the share whose
    selection includes the target."""
    picks = [chosen for player, chosen in answers if player != author]
    correct = sum(target in chosen for chosen in picks)
    return {
        "selections": len(picks),
        "correct": correct,
        "share": correct / len(picks) if picks else None,
    }


def words_key(words: Sequence[str], relations: set[str]) -> tuple[object, ...]:
    """An order-free key of a description: its words as a set, and for a relational one the
    referent's and the landmark's apart (``red next_to blue`` is not ``blue next_to red``)."""
    at = [i for i, w in enumerate(words) if w in relations]
    if len(at) != 1:
        return (frozenset(words),)
    i = at[0]
    return (frozenset(words[:i]), words[i], frozenset(words[i + 1 :]))


def _best_first(row: dict[str, Any]) -> tuple[bool, float, int]:
    return (row["share"] is None, -(row["share"] or 0.0), -row["selections"])


def description_success(
    session: Session, catalog: Catalog, model: IdentificationModel | None
) -> list[dict[str, Any]]:
    """Per environment, the model's best generated description of every object and every
    human description, with the share of people's selections that include the target; rows
    are ordered by environment, then most often identified correctly first."""
    answers: dict[int, list[tuple[str, frozenset[str]]]] = defaultdict(list)
    for s in current_selections(session, synthetic=False):
        answers[s.task_id].append((s.player_id, frozenset(s.selected)))
    relations = set(load_lexicon().relations)
    task_of = {(t.environment_id, words_key(t.symbols, relations)): t.id
               for t in catalog.tasks.values()}
    rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for h in all_human_descriptions(session):
        text = catalog.tasks[h.task_id].description if h.task_id in catalog.tasks else " ".join(
            h.symbols
        )
        rows[h.environment_id].append(
            {"source": "human", "target": h.target, "description": text, "task_id": h.task_id}
            | _success(answers.get(h.task_id, []), h.target, author=h.player_id)
        )
    if model is not None:
        for info in catalog.environments.values():
            for target in info.object_ids:
                best = describe(model, info.environment, target, top_k=1)[0]
                task_id = task_of.get((info.id, words_key(best.symbols, relations)))
                rows[info.id].append(
                    {"source": "generated", "target": target, "description": best.text,
                     "task_id": task_id} | _success(answers.get(task_id or -1, []), target)
                )
    return [
        {"environment_id": env} | row
        for env in sorted(rows)
        for row in sorted(rows[env], key=_best_first)
    ]
