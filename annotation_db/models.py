"""The tables of the annotation store (one DeclarativeBase, typed ``Mapped`` columns)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

#: Deterministic constraint names, so migrations look the same on SQLite and PostgreSQL.
NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

OUTCOMES = ("selected", "none", "skip")
JOB_STATES = ("queued", "running", "done", "failed")
MAX_DISPLAY_NAME = 40
MAX_DESCRIPTION = 200
MAX_CLIENT_ID = 64


def utcnow() -> datetime:
    """The current time, timezone-aware UTC."""
    return datetime.now(UTC)


class Base(DeclarativeBase):
    """The one declarative base of the store."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class Player(Base):
    """An annotator: a person playing the game, or a simulated annotator of the synthetic seed."""

    __tablename__ = "players"

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    display_name: Mapped[str] = mapped_column(String(MAX_DISPLAY_NAME))
    token_hash: Mapped[str | None] = mapped_column(String(64), unique=True)
    synthetic: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class EnvironmentRow(Base):
    """One environment: its image, the objects' masks (RLE), outlines and raw features."""

    __tablename__ = "environments"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    category: Mapped[int | None] = mapped_column(Integer)
    image_png: Mapped[bytes] = mapped_column(LargeBinary)
    image_width: Mapped[int] = mapped_column(Integer)
    image_height: Mapped[int] = mapped_column(Integer)
    object_ids: Mapped[list[str]] = mapped_column(JSON)
    #: One run-length encoding per object (see :mod:`annotation_db.masks`).
    masks: Mapped[list[dict[str, Any]]] = mapped_column(JSON)
    #: One image-pixel polygon [[x, y], ...] per object.
    outlines: Mapped[list[list[list[int]]]] = mapped_column(JSON)
    feature_names: Mapped[list[str]] = mapped_column(JSON)
    features: Mapped[list[list[float]]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Description(Base):
    """A symbolic description, e.g. ``"green left"`` (normalised: lower case, single spaces)."""

    __tablename__ = "descriptions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    text: Mapped[str] = mapped_column(String(MAX_DESCRIPTION), unique=True)


class Task(Base):
    """An identification task: one description in one environment."""

    __tablename__ = "tasks"
    __table_args__ = (
        UniqueConstraint(
            "environment_id", "description_id", name="uq_tasks_environment_description"
        ),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    environment_id: Mapped[str] = mapped_column(ForeignKey("environments.id"), index=True)
    description_id: Mapped[int] = mapped_column(ForeignKey("descriptions.id"), index=True)
    is_gold: Mapped[bool] = mapped_column(Boolean, default=False)
    #: The unambiguous answer of a gold task (object ids), else null.
    gold_answer: Mapped[list[str] | None] = mapped_column(JSON)

    environment: Mapped[EnvironmentRow] = relationship(lazy="joined")
    description: Mapped[Description] = relationship(lazy="joined")


class Selection(Base):
    """One submitted answer; never updated: a correction is a new row naming ``supersedes_id``."""

    __tablename__ = "selections"
    __table_args__ = (
        CheckConstraint("outcome IN ('selected', 'none', 'skip')", name="outcome"),
        Index("ix_selections_task_synthetic", "task_id", "synthetic"),
        Index("ix_selections_player_task", "player_id", "task_id"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    player_id: Mapped[str] = mapped_column(ForeignKey("players.id"))
    task_id: Mapped[int] = mapped_column(ForeignKey("tasks.id"))
    outcome: Mapped[str] = mapped_column(String(10))
    selected: Mapped[list[str]] = mapped_column(JSON)
    client_id: Mapped[str] = mapped_column(String(MAX_CLIENT_ID), unique=True)
    synthetic: Mapped[bool] = mapped_column(Boolean, default=False)
    supersedes_id: Mapped[int | None] = mapped_column(ForeignKey("selections.id"))
    #: Jaccard agreement with the gold answer when the task is gold, else null.
    gold_agreement: Mapped[float | None] = mapped_column(Float)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class ModelVersion(Base):
    """A trained model: its parameters (the model's JSON), training data snapshot and metrics."""

    __tablename__ = "model_versions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    version: Mapped[str] = mapped_column(String(64), unique=True)
    parameters: Mapped[dict[str, Any]] = mapped_column(JSON)
    #: sha256 over the training identifications (selection ids and their answers).
    training_hash: Mapped[str] = mapped_column(String(64))
    training_selection_ids: Mapped[list[int]] = mapped_column(JSON)
    n_identifications: Mapped[int] = mapped_column(Integer)
    include_synthetic: Mapped[bool] = mapped_column(Boolean)
    metrics: Mapped[dict[str, Any]] = mapped_column(JSON)
    active: Mapped[bool] = mapped_column(Boolean, default=False, index=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class RetrainJob(Base):
    """A retraining run and its progress, as the admin page shows it."""

    __tablename__ = "retrain_jobs"
    __table_args__ = (
        CheckConstraint("state IN ('queued', 'running', 'done', 'failed')", name="state"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    state: Mapped[str] = mapped_column(String(10), default="queued")
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    message: Mapped[str] = mapped_column(Text, default="")
    include_synthetic: Mapped[bool] = mapped_column(Boolean, default=True)
    model_version: Mapped[str | None] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class HumanDescription(Base):
    """A description a player wrote for a target object (the game's describe round).

    It is stored with the identification task it became (environment x description), which
    other players are then assigned; ``client_id`` makes the submit exactly-once.
    """

    __tablename__ = "human_descriptions"
    __table_args__ = (
        Index("ix_human_descriptions_environment_target", "environment_id", "target"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    player_id: Mapped[str] = mapped_column(ForeignKey("players.id"), index=True)
    environment_id: Mapped[str] = mapped_column(ForeignKey("environments.id"))
    #: The object the player described.
    target: Mapped[str] = mapped_column(String(32))
    #: The lexicon symbols in the player's order.
    symbols: Mapped[list[str]] = mapped_column(JSON)
    task_id: Mapped[int] = mapped_column(ForeignKey("tasks.id"), index=True)
    client_id: Mapped[str] = mapped_column(String(MAX_CLIENT_ID), unique=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
