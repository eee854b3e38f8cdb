"""Request and response models of the HTTP contract (pydantic, apart from the tables)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from backend.api import errors

ObjectId = Field(min_length=1, max_length=32)


class Strict(BaseModel):
    """Request bodies refuse fields the contract does not name."""

    model_config = ConfigDict(extra="forbid")


class Health(BaseModel):
    """Liveness and the version of the model serving."""

    status: Literal["ok"] = "ok"
    model_version: str | None


class LexiconOut(BaseModel):
    """The lexicon symbols and each one's feature group."""

    symbols: list[str]
    groups: dict[str, str]
    all_groups: dict[str, list[str]] = Field(
        default_factory=dict, description="every feature group of each symbol, primary first"
    )
    relations: list[str] = Field(
        default_factory=list,
        description="relation words (`red next_to blue`); only those the serving model has "
        "parameters for",
    )


class PlayerCreate(Strict):
    """A new player; no display name plays anonymously."""

    display_name: str | None = Field(None, max_length=40)


class PlayerOut(BaseModel):
    """The new player's id and token (send it as X-Player-Token)."""

    player_id: str
    token: str
    display_name: str


class Progress(BaseModel):
    """Tasks the player has done and the current goal."""

    done: int
    goal: int


class ObjectOutline(BaseModel):
    """An object and its mask contour as an image-pixel polygon."""

    id: str
    outline: list[list[int]]


class TaskOut(BaseModel):
    """One task to play: the image, the description and the objects' outlines."""

    task_id: int
    environment_id: str
    description: str
    image_url: str
    image_width: int
    image_height: int
    objects: list[ObjectOutline]
    progress: Progress


class SelectionCreate(Strict):
    """One answer. ``selected`` is non-empty exactly when outcome is 'selected'."""

    task_id: int = Field(ge=1, le=2**31 - 1)
    outcome: Literal["selected", "none", "skip"]
    selected: list[str] = Field(default_factory=list, max_length=64)
    client_id: str = Field(min_length=8, max_length=64, pattern=r"^[A-Za-z0-9_-]+$")

    @model_validator(mode="after")
    def _selected_matches_outcome(self) -> SelectionCreate:
        if any(not 1 <= len(s) <= 32 for s in self.selected):
            raise ValueError("object ids in 'selected' are 1-32 characters")
        if self.outcome == "selected" and not self.selected:
            raise ValueError(errors.SELECTED_REQUIRED)
        if self.outcome != "selected" and self.selected:
            raise ValueError(errors.SELECTED_FORBIDDEN.format(outcome=self.outcome))
        return self


class ModelGuess(BaseModel):
    """The model's answer to the task, shown after the submit."""

    object_id: str
    probabilities: dict[str, float]


class SelectionOut(BaseModel):
    """The stored selection (or the first one, for a repeated client_id)."""

    selection_id: int
    duplicate: bool
    model_guess: ModelGuess | None
    progress: Progress


class EnvironmentSummary(BaseModel):
    """An environment in the list."""

    id: str
    category: int | None
    n_objects: int
    image_url: str


class EnvironmentOut(BaseModel):
    """An environment with its image size and the objects' outlines."""

    id: str
    category: int | None
    image_url: str
    image_width: int
    image_height: int
    objects: list[ObjectOutline]


class IdentifyRequest(Strict):
    """A description and exactly one environment source: stored id, scene, or image."""

    description: str = Field(min_length=1, max_length=200)
    environment_id: str | None = Field(None, min_length=1, max_length=32)
    scene: dict[str, Any] | None = None
    image: str | None = Field(None, min_length=1, max_length=12_000_000)
    depth: str | None = Field(None, min_length=1, max_length=12_000_000)
    labels: str | None = Field(None, min_length=1, max_length=12_000_000)
    listener: Literal["literal", "pragmatic"] = Field(
        "literal",
        description="literal: the trained model; pragmatic: the RSA listener L1 built on it",
    )

    @model_validator(mode="after")
    def _one_source(self) -> IdentifyRequest:
        sources = [self.environment_id, self.scene, self.image]
        if sum(s is not None for s in sources) != 1:
            raise ValueError(errors.IDENTIFY_ONE_SOURCE)
        if self.image is None and (self.depth is not None or self.labels is not None):
            raise ValueError(errors.IDENTIFY_IMAGE_EXTRAS)
        return self


class IdentifiedObject(BaseModel):
    """One object's probability and each symbol's contribution to its score."""

    id: str
    probability: float
    contributions: dict[str, float]


class IdentifyResponse(BaseModel):
    """Every object of the environment, in its order, and the model version that computed it."""

    objects: list[IdentifiedObject]
    model_version: str


class RetrainRequest(Strict):
    """Whether the synthetic seed joins the human selections in training."""

    include_synthetic: bool = True


class RetrainStarted(BaseModel):
    """The queued job's id."""

    job_id: int


class RetrainJobOut(BaseModel):
    """A retrain job's state and progress."""

    state: Literal["queued", "running", "done", "failed"]
    progress: float
    message: str
    model_version: str | None


class ModelVersionOut(BaseModel):
    """A stored model version."""

    version: str
    created_at: str
    active: bool
    n_identifications: int
    include_synthetic: bool
    metrics: dict[str, Any]


class ImportResultOut(BaseModel):
    """How many lines an import stored and how many were already there (selections and human
    descriptions together), and how many of them were human descriptions."""

    imported: int
    skipped_duplicates: int
    human_descriptions_imported: int = 0
    human_descriptions_skipped: int = 0


class GeneratedTasksOut(BaseModel):
    """What ``POST /api/admin/generated-tasks`` stored: objects described, and of their distinct
    generated descriptions, the new tasks and those that already were tasks."""

    generated: int
    added: int
    existing: int
    model_version: str


class ErrorOut(BaseModel):
    """Every error answer."""

    detail: str


class DescribeTaskOut(BaseModel):
    """A describe round: the environment, the target to describe and the words to use."""

    environment_id: str
    image_url: str
    image_width: int
    image_height: int
    target: ObjectOutline
    objects: list[ObjectOutline]
    lexicon: list[str]
    relations: list[str] = Field(
        default_factory=list,
        description="relation words the description may use once, landmark words after it",
    )


class HumanDescriptionCreate(Strict):
    """A player's description of a target in the player's order: 1-4 lexicon symbols, and at
    most one relation word with the landmark's symbols after it (``red next_to blue``)."""

    environment_id: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$")
    target: str = ObjectId
    symbols: list[str] = Field(min_length=1, max_length=5)
    client_id: str = Field(min_length=8, max_length=64, pattern=r"^[A-Za-z0-9_-]+$")


class ModelReading(BaseModel):
    """The object the serving model thinks a description means, and its probability."""

    object_id: str
    probability: float


class HumanDescriptionOut(BaseModel):
    """The stored description (or the first one, for a repeated client_id) and its task."""

    description_id: int
    task_id: int
    duplicate: bool
    model_says: ModelReading | None
