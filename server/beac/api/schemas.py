"""Request and response bodies of the HTTP API, and the error responses it documents."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

Scalar = float | int | str | bool


class SessionRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    patch: str = Field(..., max_length=200)
    settings: dict[str, Scalar] = Field(default_factory=dict, max_length=200)


class SessionCreated(BaseModel):
    id: str = Field(..., description="the session, with 'token': control it")
    token: str = Field(..., description="send as X-Session-Token (REST) or ?token= (websocket)")
    viewer: str = Field(..., description="the read-only id for the viewer link")
    patch: str
    mode: str


class SettingsChange(BaseModel):
    model_config = ConfigDict(extra="forbid")

    values: dict[str, Scalar] = Field(..., min_length=1, max_length=64,
                                      description="NAME: VALUE, as the websocket's 'set'")


class Problem(BaseModel):
    """An error: what is wrong and what to do (a list of fields for a 422)."""

    detail: str | list[dict[str, Any]]


_MEANING = {
    400: "the body is not JSON",
    401: "no X-API-Key, or a wrong one",
    403: "refused: a missing or wrong token, a page from another origin, or the job "
         "endpoints off",
    404: "no such patch, session, job or figure",
    409: "the job is not done, or an Idempotency-Key reused for another request",
    413: "the request body is larger than BEAC_MAX_BODY_BYTES",
    421: "the Host header names another server",
    422: "a value that cannot be used: the field is named",
    429: "too many requests or jobs: try later (see Retry-After)",
    503: "figure export needs Chromium, or too many renders are waiting (see Retry-After)",
    504: "the render took longer than BEAC_RENDER_TIMEOUT_S",
}


def errors(*codes: int, ok: tuple[str, ...] = ()) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` for the error codes a route can answer, and the media
    types of its 200 when it is not JSON (``ok``)."""
    out: dict[int | str, dict[str, Any]] = {c: {"model": Problem, "description": _MEANING[c]}
                                            for c in codes}
    if ok:
        out[200] = {"content": {m: {} for m in ok}, "description": "the file"}
    return out


Volts = Annotated[float, Field(ge=-1e4, le=1e4)]
"""A trace value: the BEAC's outputs stay within about ±51 V; far beyond is not a trace."""
Seconds = Annotated[float, Field(ge=-1e9, le=1e9)]


class SeriesBody(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    name: str = Field(..., max_length=40)
    label: str = Field("", max_length=80)
    unit: str = Field("", max_length=40)
    per_volt: float = Field(1.0, description="physical units per volt (1e-9 to 1e9 in "
                            "magnitude)")
    volts: list[Volts | None]

    @field_validator("per_volt")
    @classmethod
    def _scale(cls, v: float) -> float:
        if not 1e-9 <= abs(v) <= 1e9:
            raise ValueError("per_volt must be between 1e-9 and 1e9 in magnitude")
        return v


class FigureBody(BaseModel):
    """A figure drawn from the console's own traces (what it has on paper)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    kind: Literal["xy", "recorder"]
    title: str = Field("", max_length=200)
    x: SeriesBody | None = None
    y: SeriesBody | None = None
    t: list[Seconds] | None = None
    channels: list[SeriesBody] = Field(default_factory=list, max_length=8)
    marks: list[Seconds] = Field(default_factory=list, max_length=5000)
