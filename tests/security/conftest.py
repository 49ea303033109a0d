"""Fixtures of the security suite: the shared server (its RSS taken after a warm-up)
and the order of the suite's last two tests."""

from __future__ import annotations

import asyncio
import json
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import httpx
import pytest
import websockets
from secutil import Server, create_session, delete_session, own_server


@pytest.fixture(scope="session")
def store_env(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., dict[str, str]]:
    """Environment for a server with its own job store (plus any extra settings)."""
    def make(**extra: str) -> dict[str, str]:
        return {"BEAC_STORE_DIR": str(tmp_path_factory.mktemp("sec-store")), **extra}
    return make


@dataclass
class Shared:
    """The shared server, its RSS after the warm-up, and the highest RSS seen since
    (sampled every 0.1 s for the whole suite)."""

    server: Server
    rss_before_mb: float
    rss_peak_mb: list[float]


@pytest.fixture(scope="session")
def shared(store_env: Callable[..., dict[str, str]]) -> Iterator[Shared]:
    """The server the non-wedging attacks share; its RSS is taken once it has warmed up
    (a patch compiled, a session made and streamed).  Its session cap is raised so
    that the schemathesis run's sessions do not fill it."""
    with own_server(store_env(BEAC_MAX_SESSIONS="256")) as srv:
        _warm_up(srv)
        before = srv.rss_mb()
        peak = [before]
        stop = threading.Event()

        def sample() -> None:
            while not stop.wait(0.1):
                peak[0] = max(peak[0], srv.rss_mb())

        t = threading.Thread(target=sample, daemon=True)
        t.start()
        try:
            yield Shared(srv, before, peak)
        finally:
            stop.set()
            t.join(timeout=5)


def _warm_up(srv: Server) -> None:
    httpx.get(f"{srv.http}/api/patches/fig06_mass_spring", timeout=30)
    s = create_session(srv)

    async def stream() -> None:
        async with websockets.connect(f"{srv.ws}/ws/sessions/{s['id']}?token={s['token']}",
                                      open_timeout=10, close_timeout=2) as ws:
            await ws.send(json.dumps({"type": "mode", "id": 1, "mode": "OPERATE"}))
            end = time.monotonic() + 2.0
            while time.monotonic() < end:
                await asyncio.wait_for(ws.recv(), 5)

    asyncio.run(stream())
    delete_session(srv, s)


@pytest.fixture
def server(shared: Shared) -> Server:
    assert shared.server.healthy(), "the shared server stopped answering /healthz"
    return shared.server


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The schemathesis run and then the RSS bound go last among the security tests:
    the run may fill the shared server's sessions, and the bound is taken after all."""
    def rank(item: pytest.Item) -> int:
        name = item.nodeid
        if "tests/security/" not in name:
            return 0
        if "test_rss" in name:
            return 3
        if "test_schemathesis" in name:
            return 2
        return 1
    items.sort(key=rank)

