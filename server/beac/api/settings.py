"""Server settings: one pydantic-settings class, environment variables ``BEAC_*``."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class ServerSettings(BaseSettings):
    """What a deployment may tune.  Every limit has a clear error when exceeded."""

    model_config = SettingsConfigDict(env_prefix="BEAC_")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    max_sessions: int = Field(32, ge=1, description="simulated machines held at once")
    session_idle_s: float = Field(1800.0, gt=0, description="idle sessions expire after this")
    max_run_computer_s: float = Field(20000.0, gt=0,
                                      description="longest synchronous run, computer seconds")
    max_run_samples: int = Field(200_000, ge=100, description="samples one run may compute")
    max_trace_points: int = Field(5000, ge=10, description="points per returned trace")
    max_clients_per_session: int = Field(64, ge=1)
    allowed_origins: list[str] = Field(default_factory=list,
                                       description="browser origins allowed on the websocket "
                                                   "besides the server's own")
    stream_fps: float = Field(25.0, gt=0, le=240, description="chunks streamed per second")
    state_hz: float = Field(5.0, gt=0, le=60, description="state messages per second")
    display_rate: float = Field(600.0, gt=0, description="samples per wall second per client")
    max_chunk_computer_s: float = Field(20.0, gt=0, description="computer time in one chunk")
    max_session_computer_s: float = Field(1e6, gt=0, description="a session stops here")
    client_queue_bytes: int = Field(1 << 20, ge=4096, description="queued bytes per client")
    max_message_bytes: int = Field(16384, ge=256)
    max_controls_per_s: float = Field(20.0, gt=0)
    store_dir: Path = Field(Path("~/.local/share/beac-console/jobs"),
                            description="the job store: SQLite database and result arrays")
    max_sweep_points: int = Field(20_000, ge=1, description="points one sweep may have")
    max_active_jobs: int = Field(8, ge=1, description="jobs queued or running at once")
    workers: int | None = Field(None, ge=1, description="local worker processes (default: "
                                                        "one per core)")
    dask_address: str | None = Field(None, description="run job points on this Dask "
                                                       "scheduler instead of locally")
    api_key: str | None = Field(None, min_length=16, description="required by the job "
                                "endpoints (X-API-Key) when the server binds beyond loopback")
    max_render_points: int = Field(100_000, ge=100, description="points a posted figure "
                                                                 "may carry")

    @property
    def loopback(self) -> bool:
        return self.host in ("localhost", "::1") or self.host.startswith("127.")
