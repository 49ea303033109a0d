"""Item 1: a 20-character quantity ("9**9**9 slug") must be refused quickly through every
door that takes a quantity, while /healthz keeps answering."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import pytest
import websockets
from secutil import ServerPool, create_session, delete_session, fig06_text, healthz_watch

BOMB = "9**9**9 slug"
QUICK_S = 3.0
"""A refusal must come within this (a request that evaluates the power never returns)."""

pytestmark = pytest.mark.timeout(60)


@pytest.fixture(scope="module")
def pool(store_env: Callable[..., dict[str, str]]) -> Iterator[ServerPool]:
    p = ServerPool(store_env())
    yield p
    p.close()


def _inline_patch(value: str) -> str:
    text = fig06_text()
    old = 'm = { value = "1 slug", meaning = "mass" }'
    assert old in text
    return text.replace(old, f'm = {{ value = "{value}", meaning = "mass" }}')


DOORS: dict[str, tuple[str, dict[str, Any]]] = {
    "session settings": ("/api/sessions",
                         {"patch": "fig06_mass_spring", "settings": {"m": BOMB}}),
    "session settings 10**10**7": ("/api/sessions",
                                   {"patch": "fig06_mass_spring",
                                    "settings": {"m": "10**10**7 slug"}}),
    "run settings": ("/api/runs", {"patch": "fig06_mass_spring", "settings": {"m": BOMB},
                                   "until": 1}),
    "sweep settings": ("/api/sweeps", {"patch": "fig06_mass_spring", "settings": {"m": BOMB},
                                       "until": 1,
                                       "grid": {"v": {"start": 0.1, "stop": 0.4, "count": 2}}}),
    "grid axis unit": ("/api/sweeps", {"patch": "fig06_mass_spring", "until": 1,
                                       "grid": {"m": {"start": 1, "stop": 2, "count": 2,
                                                      "unit": BOMB}}}),
    "inline patch parameter": ("/api/runs", {"patch_text": _inline_patch(BOMB), "until": 1}),
}


@pytest.mark.parametrize("door", list(DOORS))
def test_quantity_bomb_is_refused_quickly(pool: ServerPool, door: str) -> None:
    srv = pool.get()
    path, body = DOORS[door]
    with healthz_watch(srv):
        try:
            r = httpx.post(f"{srv.http}{path}", json=body, timeout=QUICK_S)
        except httpx.TimeoutException:
            pool.recycle()
            pytest.fail(f"{door}: no answer within {QUICK_S} s (the server is evaluating it)")
        assert 400 <= r.status_code < 500, f"{door}: {r.status_code} {r.text[:300]}"
        assert "detail" in r.json()


def test_quantity_bomb_in_a_websocket_set_gets_an_error(pool: ServerPool) -> None:
    srv = pool.get()
    s = create_session(srv)

    async def attack() -> dict[str, Any]:
        url = f"{srv.ws}/ws/sessions/{s['id']}?token={s['token']}"
        async with websockets.connect(url, open_timeout=5, close_timeout=1) as ws:
            await ws.send(json.dumps({"type": "set", "id": 7, "values": {"m": BOMB}}))
            while True:
                msg = await asyncio.wait_for(ws.recv(), QUICK_S)
                if isinstance(msg, str):
                    data = json.loads(msg)
                    if data.get("id") == 7:
                        return dict(data)

    with healthz_watch(srv):
        try:
            reply = asyncio.run(attack())
        except TimeoutError:
            pool.recycle()
            pytest.fail(f"no reply to the set within {QUICK_S} s")
        assert reply["type"] == "error", reply
        assert reply.get("field") == "m", reply
    delete_session(srv, s)
