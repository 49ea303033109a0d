"""Shared helpers: run a patch, and a real ``beac serve`` on a free loopback port."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator

import httpx
import numpy as np
import pytest

from beac.analysis.runs import RunResult, run_patch


def run(patch: str, until: float, **kw: object) -> RunResult:
    return run_patch(patch, until=until, **kw)  # type: ignore[arg-type]


def channel(res: RunResult, name: str) -> np.ndarray:
    return res.channel(name)


@pytest.fixture(scope="session")
def stroke_omega() -> float:
    """The artificial stroke runs at exactly 1 Hz (fig11_artificial_stroke)."""
    return 2.0 * np.pi


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="session")
def live_server() -> Iterator[str]:
    """``host:port`` of a ``beac serve`` subprocess (client queues capped at 64 KiB)."""
    port = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "beac.cli", "serve", "--port", str(port)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        env={**os.environ, "BEAC_CLIENT_QUEUE_BYTES": str(64 * 1024)})
    base = f"127.0.0.1:{port}"
    try:
        for _ in range(300):
            try:
                if httpx.get(f"http://{base}/healthz", timeout=0.5).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.1)
        else:
            raise RuntimeError("beac serve did not start")
        yield base
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
