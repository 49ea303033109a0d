"""Server settings: one pydantic-settings class, environment variables ``BEAC_*``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from .guards import is_loopback

Names = Annotated[list[str], NoDecode]
"""A list setting given in the environment as comma-separated names (or a JSON list)."""


def _names(value: Any) -> Any:
    if isinstance(value, str):
        text = value.strip()
        if text.startswith("["):
            import json
            return json.loads(text)
        return [v.strip() for v in text.split(",") if v.strip()]
    return value


class ServerSettings(BaseSettings):
    """What a deployment may tune.  Every limit has a clear error when exceeded."""

    model_config = SettingsConfigDict(env_prefix="BEAC_")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    max_sessions: int = Field(32, ge=1, description="simulated machines held at once")
    session_idle_s: float = Field(1800.0, gt=0, description="a session expires this long after "
                                  "its controller was last connected or active (viewers do not "
                                  "keep it alive)")
    max_sessions_per_address: int = Field(8, ge=1, description="live sessions one client "
                                          "address may hold")
    sessions_per_minute: float = Field(12.0, gt=0, description="sessions one client address "
                                       "may create a minute")
    max_run_computer_s: float = Field(20000.0, gt=0,
                                      description="longest synchronous run, computer seconds")
    max_run_samples: int = Field(200_000, ge=100, description="samples one run may compute")
    max_trace_points: int = Field(5000, ge=10, description="points per returned trace")
    max_clients_per_session: int = Field(64, ge=2, description="websockets on one session; "
                                         "one of them is always kept for the controller")
    max_connections_per_address: int = Field(64, ge=1, description="websockets one client "
                                             "address may hold open")
    max_http_connections_per_address: int = Field(256, ge=1, description="HTTP connections "
                                                  "one client address may hold open at once "
                                                  "(a websocket counts until its upgrade)")
    http_header_timeout_s: float = Field(10.0, gt=0, le=3600, description="seconds a "
                                         "connection has to send each request's headers "
                                         "(408 and closed after)")
    allowed_hosts: Names = Field(default_factory=list,
                                     description="host names this server answers to besides "
                                                 "loopback addresses and localhost (and the "
                                                 "bind address); '*' for any")
    allowed_origins: Names = Field(default_factory=list,
                                       description="browser origins allowed to open websockets "
                                                   "and change things, besides the allowed "
                                                   "hosts")
    max_body_bytes: int = Field(1 << 20, ge=1024, description="largest request body")
    stream_fps: float = Field(25.0, gt=0, le=240, description="chunks streamed per second")
    state_hz: float = Field(5.0, gt=0, le=60, description="state messages per second")
    display_rate: float = Field(600.0, gt=0, description="samples per wall second per client")
    max_chunk_computer_s: float = Field(20.0, gt=0, description="computer time in one chunk")
    max_session_computer_s: float = Field(1e6, gt=0, description="a session stops here")
    client_queue_bytes: int = Field(1 << 20, ge=4096, description="queued bytes per client")
    max_message_bytes: int = Field(16384, ge=256)
    max_controls_per_s: float = Field(20.0, gt=0)
    max_messages_per_s: float = Field(50.0, gt=0, description="websocket messages of any kind "
                                      "a connection may send a second (bursts of twice that); "
                                      "over it the connection is closed with 4429")
    max_messages_per_s_per_address: float = Field(200.0, gt=0, description="the same, summed "
                                                  "over every connection of a client address")
    store_dir: Path = Field(Path("~/.local/share/beac-console/jobs"),
                            description="the job store: SQLite database and result arrays")
    max_sweep_points: int = Field(20_000, ge=1, description="points one sweep may have")
    max_active_jobs: int = Field(8, ge=1, description="jobs queued or running at once")
    max_store_bytes: int = Field(1 << 30, ge=1 << 20, description="bytes of requests, "
                                 "results and traces the job store keeps: past it, the "
                                 "oldest finished jobs are removed as new ones come")
    workers: int | None = Field(None, ge=1, description="local worker processes (default: "
                                                        "one per core)")
    dask_address: str | None = Field(None, description="run job points on this Dask "
                                                       "scheduler instead of locally")
    api_key: str | None = Field(None, min_length=16, description="the admin key of the job "
                                "endpoints (X-API-Key): sees and cancels every job")
    api_keys: Names = Field(default_factory=list, description="user keys of the job "
                                "endpoints: each sees and cancels only its own jobs")
    max_render_points: int = Field(100_000, ge=100, description="numbers a posted figure "
                                   "may carry (volts, t and marks together)")
    max_point_wall_s: float = Field(120.0, gt=0, description="wall-clock seconds one job "
                                    "point may run before it is stopped and stored as failed")
    render_workers: int = Field(1, ge=1, le=8, description="processes that make reports and "
                                "figures (each keeps a headless Chromium)")
    render_timeout_s: float = Field(120.0, gt=0, description="longest a report or figure "
                                    "may take")
    max_queued_renders: int = Field(8, ge=1, description="reports and figures waiting at "
                                    "once; more are refused with 503")

    @field_validator("allowed_hosts", "allowed_origins", "api_keys", mode="before")
    @classmethod
    def _split(cls, value: Any) -> Any:
        return _names(value)

    @field_validator("api_keys")
    @classmethod
    def _long_keys(cls, keys: list[str]) -> list[str]:
        if any(len(k) < 16 for k in keys):
            raise ValueError("every key in BEAC_API_KEYS needs at least 16 characters")
        return keys

    @property
    def loopback(self) -> bool:
        return is_loopback(self.host)

    @property
    def keys_required(self) -> bool:
        """Job endpoints need a key: whenever keys are configured, and always off loopback."""
        return bool(self.api_key or self.api_keys) or not self.loopback
