"""Request and response models of ``POST /describe``."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field, model_validator

from backend.api.schemas import ObjectId, Strict

DESCRIBE_ONE_SOURCE = "give exactly one of 'environment_id' or 'scene'"


class DescribeRequest(Strict):
    """The object to describe and exactly one environment source: stored id or scene."""

    target: str = ObjectId
    environment_id: str | None = Field(None, min_length=1, max_length=32)
    scene: dict[str, Any] | None = None
    max_symbols: int = Field(3, ge=1, le=4, description="at most this many symbols (1-4)")
    top_k: int = Field(5, ge=1, le=50, description="how many descriptions, best first")
    method: Literal["exact", "rsa"] = Field(
        "exact", description="exact search (ranking rule in docs/describe.md) or the RSA speaker"
    )
    listener: Literal["literal", "pragmatic"] = Field(
        "literal", description="whose probability of the target the exact search ranks by"
    )

    @model_validator(mode="after")
    def _one_source(self) -> DescribeRequest:
        if (self.environment_id is None) == (self.scene is None):
            raise ValueError(DESCRIBE_ONE_SOURCE)
        return self


class DescriptionOut(BaseModel):
    """One generated description and the listener's probability of the target under it."""

    description: str
    probability: float
    singles_out: bool


class DescribeResponse(BaseModel):
    """The descriptions of the target, best first, and the model version that made them."""

    target: str
    descriptions: list[DescriptionOut]
    method: str
    listener: str
    model_version: str
