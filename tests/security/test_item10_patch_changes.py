"""Item 10: a controller changing patch as fast as it may, in every session its address
may hold, with 30 viewers watching one of them, leaves /healthz alone.

A patch change used to load and compile the patch from its files on the event loop
(pescara's: 15 ms), and to build the whole hello once for every client it told (2-3 ms
each): eight sessions changing patch 19 times a second held /healthz back 0.7 s
(median) to 4 s, and one session changing patch with 30 viewers, to 1.1 s."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Callable, Iterator

import pytest
import websockets
from secutil import ServerPool, create_session, delete_session, healthz_watch

pytestmark = pytest.mark.timeout(120)

FLOOD_S = 4.0
CHANGES_PER_S = 19.0
"""Just under the controls a controller may send a second (BEAC_MAX_CONTROLS_PER_S, 20)."""
PATCHES = ("pescara", "fig25_relay_driver", "fig09_isentropic")


@pytest.fixture(scope="module")
def pool(store_env: Callable[..., dict[str, str]]) -> Iterator[ServerPool]:
    p = ServerPool(store_env())
    yield p
    p.close()


async def _change_patches(ws_base: str, sessions: list[dict], viewers: int) -> tuple[int, int]:
    """Each session's controller changes patch CHANGES_PER_S times a second for FLOOD_S,
    beside ``viewers`` viewers of the first session; (changes sent, hellos the viewers
    read)."""
    async def controller(s: dict) -> int:
        url = f"{ws_base}/ws/sessions/{s['id']}?token={s['token']}"
        async with websockets.connect(url, max_size=None) as ws:
            async def drain() -> None:
                async for _ in ws:
                    pass
            reader = asyncio.create_task(drain())
            sent, end = 0, time.monotonic() + FLOOD_S
            while time.monotonic() < end:
                await ws.send(json.dumps({"type": "patch", "id": sent,
                                          "patch": PATCHES[sent % len(PATCHES)]}))
                sent += 1
                await asyncio.sleep(1 / CHANGES_PER_S)
            reader.cancel()
            return sent

    async def viewer(s: dict) -> int:
        hellos = 0
        async with websockets.connect(f"{ws_base}/ws/sessions/{s['viewer']}",
                                      max_size=None) as ws:
            end = time.monotonic() + FLOOD_S + 1.0
            while time.monotonic() < end:
                try:
                    msg = await asyncio.wait_for(ws.recv(), timeout=0.5)
                except TimeoutError:
                    continue
                hellos += isinstance(msg, str) and msg.startswith('{"type": "hello"')
        return hellos

    watching = [asyncio.create_task(viewer(sessions[0])) for _ in range(viewers)]
    await asyncio.sleep(0.5)
    sent = await asyncio.gather(*(controller(s) for s in sessions))
    return sum(sent), sum(await asyncio.gather(*watching))


@pytest.mark.parametrize("n_sessions, viewers", [(8, 0), (1, 30)])
def test_patch_changes_as_fast_as_allowed_leave_healthz_alone(pool: ServerPool,
                                                             n_sessions: int,
                                                             viewers: int) -> None:
    srv = pool.get()
    sessions = [create_session(srv) for _ in range(n_sessions)]
    try:
        with healthz_watch(srv):
            sent, hellos = asyncio.run(_change_patches(srv.ws, sessions, viewers))
        assert sent >= n_sessions * FLOOD_S * CHANGES_PER_S * 0.7, sent
        # every viewer is told of the changes (a hello each, the first one's included)
        assert hellos >= viewers * sent * 0.5, (hellos, sent)
    finally:
        for s in sessions:
            delete_session(srv, s)
