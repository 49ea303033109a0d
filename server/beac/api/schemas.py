"""Request and response bodies of the HTTP API."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

Scalar = float | int | str | bool


class RunRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    patch: str = Field(..., max_length=200, description="a patch id from /api/patches")
    settings: dict[str, Scalar] = Field(default_factory=dict, max_length=200,
                                        description="NAME: VALUE, as beac run --set")
    until: float | None = Field(None, description="computer seconds")
    until_real: float | None = Field(None, description="seconds of the real machine")
    sample_dt: float | None = Field(None, gt=0, description="sample interval, computer s")
    points: int = Field(1000, ge=10, le=100_000, description="points per returned trace")


class SessionRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    patch: str = Field(..., max_length=200)
    settings: dict[str, Scalar] = Field(default_factory=dict, max_length=200)


class SessionCreated(BaseModel):
    id: str
    token: str
    patch: str
    mode: str


class ErrorBody(BaseModel):
    detail: list[dict[str, Any]]
