"""Server settings: one pydantic-settings class, environment variables ``BEAC_*``."""

from __future__ import annotations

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
