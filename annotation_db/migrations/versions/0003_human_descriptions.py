"""human descriptions (the game's describe round)

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14 10:40:00

Descriptions players write for a target object; each names the task it became.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """Create the human_descriptions table and its indexes."""
    op.create_table(
        "human_descriptions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("player_id", sa.String(length=36), nullable=False),
        sa.Column("environment_id", sa.String(length=32), nullable=False),
        sa.Column("target", sa.String(length=32), nullable=False),
        sa.Column("symbols", sa.JSON(), nullable=False),
        sa.Column("task_id", sa.Integer(), nullable=False),
        sa.Column("client_id", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["player_id"], ["players.id"], name=op.f("fk_human_descriptions_player_id_players")
        ),
        sa.ForeignKeyConstraint(
            ["environment_id"],
            ["environments.id"],
            name=op.f("fk_human_descriptions_environment_id_environments"),
        ),
        sa.ForeignKeyConstraint(
            ["task_id"], ["tasks.id"], name=op.f("fk_human_descriptions_task_id_tasks")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_human_descriptions")),
        sa.UniqueConstraint("client_id", name=op.f("uq_human_descriptions_client_id")),
    )
    op.create_index(
        "ix_human_descriptions_environment_target",
        "human_descriptions",
        ["environment_id", "target"],
    )
    op.create_index(
        op.f("ix_human_descriptions_player_id"), "human_descriptions", ["player_id"]
    )
    op.create_index(op.f("ix_human_descriptions_task_id"), "human_descriptions", ["task_id"])


def downgrade() -> None:
    """Drop the human_descriptions table."""
    op.drop_index(op.f("ix_human_descriptions_task_id"), table_name="human_descriptions")
    op.drop_index(op.f("ix_human_descriptions_player_id"), table_name="human_descriptions")
    op.drop_index("ix_human_descriptions_environment_target", table_name="human_descriptions")
    op.drop_table("human_descriptions")
