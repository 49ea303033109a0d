"""Request and response bodies of the HTTP API."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

Scalar = float | int | str | bool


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
