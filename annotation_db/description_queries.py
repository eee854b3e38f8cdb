"""Queries of the human descriptions (the describe round) for the admin export and import.

Writes run inside the caller's transaction, so an import stores all of its lines or none.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from annotation_db.models import Description, HumanDescription, Player, Task


def human_description_export_rows(session: Session) -> list[dict[str, Any]]:
    """Every human description with its player's name and its task's text, oldest first."""
    query = (
        select(HumanDescription, Player.display_name, Description.text)
        .join(Player, Player.id == HumanDescription.player_id)
        .join(Task, Task.id == HumanDescription.task_id)
        .join(Description, Description.id == Task.description_id)
        .order_by(HumanDescription.id)
    )
    return [
        {
            "description_id": h.id,
            "client_id": h.client_id,
            "player_id": h.player_id,
            "display_name": name,
            "task_id": h.task_id,
            "environment_id": h.environment_id,
            "target": h.target,
            "symbols": list(h.symbols),
            "description": text,
            "created_at": h.created_at.isoformat(),
        }
        for h, name, text in session.execute(query)
    ]


def existing_human_description_client_ids(session: Session, client_ids: Sequence[str]) -> set[str]:
    """Which of ``client_ids`` human descriptions are already stored under."""
    found: set[str] = set()
    for start in range(0, len(client_ids), 500):
        chunk = list(client_ids[start : start + 500])
        query = select(HumanDescription.client_id).where(HumanDescription.client_id.in_(chunk))
        found.update(session.scalars(query))
    return found
