"""Item 2: a tokenless websocket flooding pings, garbage or binary is closed with 4429,
while another client's stream carries on and /healthz keeps answering."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import Callable, Iterator

import pytest
import websockets
from secutil import ServerPool, create_session, delete_session, healthz_watch
from websockets.exceptions import ConnectionClosed

FLOOD_S = 4.0
"""The flood stops by itself after this, or after MAX_MESSAGES."""
MAX_MESSAGES = 60_000
STREAM_WINDOW_S = 1.5
"""The controller's frames are counted over this long from the flood's start."""
PAYLOADS: dict[str, str | bytes] = {
    "ping": json.dumps({"type": "ping", "id": 1}),
    "garbage": "{not json",
    "binary": b"\x00" * 32,
}

pytestmark = pytest.mark.timeout(90)


@pytest.fixture(scope="module")
def pool(store_env: Callable[..., dict[str, str]]) -> Iterator[ServerPool]:
    p = ServerPool(store_env())
    yield p
    p.close()


async def _flood_beside_a_stream(ws_base: str, sid: str, token: str,
                                 payload: str | bytes) -> tuple[int | None, int, int]:
    """(close code of the flooder, messages it sent, frames the controller received
    while the flood ran)."""
    ctl_url = f"{ws_base}/ws/sessions/{sid}?token={token}"
    async with websockets.connect(ctl_url, open_timeout=5, close_timeout=1,
                                  max_size=None) as ctl:
        await ctl.send(json.dumps({"type": "mode", "id": 1, "mode": "OPERATE"}))
        frames = 0
        flood_over = asyncio.Event()

        window_end = time.monotonic() + STREAM_WINDOW_S

        async def watch_stream() -> None:
            # frames over a fixed window from the flood's start, however soon it is closed
            nonlocal frames
            while not flood_over.is_set() or time.monotonic() < window_end:
                try:
                    msg = await asyncio.wait_for(ctl.recv(), 0.5)
                except TimeoutError:
                    continue
                if isinstance(msg, bytes):
                    frames += 1

        reader = asyncio.create_task(watch_stream())
        sent = 0
        code: int | None = None
        async with websockets.connect(f"{ws_base}/ws/sessions/{sid}", open_timeout=5,
                                      close_timeout=1, max_size=None) as flooder:
            async def drain() -> None:
                async for _ in flooder:
                    pass

            drainer = asyncio.create_task(drain())
            end = time.monotonic() + FLOOD_S
            try:
                while sent < MAX_MESSAGES and time.monotonic() < end:
                    await asyncio.wait_for(flooder.send(payload), max(0.01, end - time.monotonic()))
                    sent += 1
                    if sent % 200 == 0:
                        await asyncio.sleep(0)
            except (ConnectionClosed, TimeoutError):
                pass
            with contextlib.suppress(ConnectionClosed, TimeoutError):
                await asyncio.wait_for(drainer, 3)
            drainer.cancel()
            code = flooder.close_code
        flood_over.set()
        await reader
        return code, sent, frames


@pytest.mark.parametrize("kind", list(PAYLOADS))
def test_websocket_flood_is_closed_with_4429(pool: ServerPool, kind: str) -> None:
    srv = pool.get()
    s = create_session(srv)
    with healthz_watch(srv):
        t0 = time.monotonic()
        code, sent, frames = asyncio.run(
            _flood_beside_a_stream(srv.ws, s["id"], s["token"], PAYLOADS[kind]))
        took = time.monotonic() - t0
        assert code == 4429, f"{kind} flood of {sent} messages: closed with {code}"
        # the controller's stream (25 frames a second) kept coming through the flood
        assert frames >= 5, f"the other client got {frames} frames in {took:.1f} s"
    delete_session(srv, s)
