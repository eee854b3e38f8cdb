"""index selections by player and task

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14 09:26:00

The per-player queries (tasks answered, progress) read only this index.
"""

from __future__ import annotations

from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """Replace the player index by a (player, task) index."""
    op.drop_index("ix_selections_player_id", table_name="selections")
    op.create_index("ix_selections_player_task", "selections", ["player_id", "task_id"])


def downgrade() -> None:
    """Back to the player index."""
    op.drop_index("ix_selections_player_task", table_name="selections")
    op.create_index("ix_selections_player_id", "selections", ["player_id"])
