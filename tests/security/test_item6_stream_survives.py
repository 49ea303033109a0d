"""Item 6: a controller ``set`` that overflows ("2**1024" for the mass) gets an error, and
the stream keeps going: frames still arrive afterwards."""

from __future__ import annotations

import asyncio
import json
import time
from typing import Any

import pytest
import websockets
from secutil import Server, create_session, delete_session, healthz_watch

pytestmark = pytest.mark.timeout(60)


async def _overflow_then_count(srv: Server, s: dict[str, Any]) -> tuple[dict[str, Any] | None, int]:
    url = f"{srv.ws}/ws/sessions/{s['id']}?token={s['token']}"
    async with websockets.connect(url, open_timeout=5, close_timeout=1, max_size=None) as ws:
        await ws.send(json.dumps({"type": "mode", "id": 1, "mode": "OPERATE"}))
        await ws.send(json.dumps({"type": "set", "id": 2, "values": {"m": "2**1024"}}))
        reply = None
        frames_after = 0
        end = time.monotonic() + 6.0
        while time.monotonic() < end:
            try:
                msg = await asyncio.wait_for(ws.recv(), max(0.01, end - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(msg, bytes):
                if reply is not None:
                    frames_after += 1
            elif json.loads(msg).get("id") == 2:
                reply = json.loads(msg)
        return reply, frames_after


def test_overflowing_set_gets_an_error_and_the_stream_goes_on(server: Server) -> None:
    s = create_session(server)
    try:
        with healthz_watch(server):
            reply, frames = asyncio.run(_overflow_then_count(server, s))
            assert reply is not None, "no reply to the set within 6 s (the stream task died)"
            assert reply["type"] == "error" and reply.get("field") == "m", reply
            assert frames >= 10, f"{frames} frames after the error"
    finally:
        delete_session(server, s)
