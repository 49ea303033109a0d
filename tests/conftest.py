"""Shared helpers: run a patch, and a real ``beac serve`` on a free loopback port."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator

import numpy as np
import pytest

from beac.analysis.runs import RunResult, run_patch
from beac.api.local import running_server

_STORE = tempfile.mkdtemp(prefix="beac-test-store-")


def pytest_configure(config: pytest.Config) -> None:
    # servers made with default settings keep their jobs here, not in the user's home
    os.environ["BEAC_STORE_DIR"] = _STORE


def pytest_unconfigure(config: pytest.Config) -> None:
    shutil.rmtree(_STORE, ignore_errors=True)


def run(patch: str, until: float, **kw: object) -> RunResult:
    return run_patch(patch, until=until, **kw)  # type: ignore[arg-type]


def channel(res: RunResult, name: str) -> np.ndarray:
    return res.channel(name)


@pytest.fixture(scope="session")
def stroke_omega() -> float:
    """The artificial stroke runs at exactly 1 Hz (fig11_artificial_stroke)."""
    return 2.0 * np.pi


@pytest.fixture(scope="session")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """``host:port`` of a ``beac serve`` subprocess (client queues capped at 64 KiB).

    Every test comes from 127.0.0.1, so the per-address session limits are raised to
    what the whole suite makes."""
    store = tmp_path_factory.mktemp("live-store")
    with running_server({"BEAC_CLIENT_QUEUE_BYTES": str(64 * 1024),
                         "BEAC_STORE_DIR": str(store), "BEAC_MAX_SESSIONS": "200",
                         "BEAC_MAX_SESSIONS_PER_ADDRESS": "200",
                         "BEAC_SESSIONS_PER_MINUTE": "600"}) as (base, _):
        yield base
