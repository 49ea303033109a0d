"""Shared helpers: run a patch, and a real ``beac serve`` on a free loopback port."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from beac.analysis.runs import RunResult, run_patch
from beac.api.local import running_server


def run(patch: str, until: float, **kw: object) -> RunResult:
    return run_patch(patch, until=until, **kw)  # type: ignore[arg-type]


def channel(res: RunResult, name: str) -> np.ndarray:
    return res.channel(name)


@pytest.fixture(scope="session")
def stroke_omega() -> float:
    """The artificial stroke runs at exactly 1 Hz (fig11_artificial_stroke)."""
    return 2.0 * np.pi


@pytest.fixture(scope="session")
def live_server() -> Iterator[str]:
    """``host:port`` of a ``beac serve`` subprocess (client queues capped at 64 KiB)."""
    with running_server({"BEAC_CLIENT_QUEUE_BYTES": str(64 * 1024)}) as (base, _):
        yield base
