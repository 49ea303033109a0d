"""Against a real ``beac serve`` subprocess on a free loopback port, with the
``websockets`` client: streamed samples equal ``beac run``; a stalled client
neither delays a fast one nor grows the server's queues past their cap."""

from __future__ import annotations

import asyncio
import json
import time

import httpx
import numpy as np
import pytest
import websockets

from beac.analysis.runs import run_patch
from beac.api.stream import decode_samples


@pytest.fixture(scope="module")
def server(live_server: str) -> str:
    return live_server


def _create(base: str, patch: str) -> dict:
    r = httpx.post(f"http://{base}/api/sessions", json={"patch": patch})
    assert r.status_code == 201
    return r.json()


async def _collect(url: str, t_until: float, controls: list[dict]) -> tuple[dict, list]:
    frames = []
    async with websockets.connect(url, max_size=None) as ws:
        hello = json.loads(await ws.recv())
        for c in controls:
            await ws.send(json.dumps(c))
        while True:
            msg = await asyncio.wait_for(ws.recv(), 20)
            if isinstance(msg, bytes):
                meta, data = decode_samples(msg)
                frames.append((meta, data.copy()))
                if meta["t0"] + meta["dt"] * (len(data) - 1) >= t_until:
                    return hello, frames


def test_streamed_samples_match_beac_run(server: str) -> None:
    s = _create(server, "fig23_friction")
    url = f"ws://{server}/ws/sessions/{s['id']}?token={s['token']}"
    hello, frames = asyncio.run(_collect(url, 4.0, [
        {"type": "speed", "id": 1, "speed": "max"}, {"type": "mode", "id": 2, "mode": "OPERATE"}]))
    t = np.concatenate([m["t0"] + m["dt"] * np.arange(len(d)) for m, d in frames])
    v = np.concatenate([d for _, d in frames])
    assert np.all(np.diff(t) > 0) and t[0] == 0.0       # contiguous, from the start
    ref = run_patch("fig23_friction", until=4.0)
    names = [c["name"] for c in hello["channels"]]
    sel = t <= 4.0 + 1e-9
    for i, name in enumerate(names):
        expect = ref.channel_volts(name)[: sel.sum()]
        assert np.allclose(v[sel, i], expect.astype(np.float32), rtol=1e-6, atol=1e-6), name


async def _slow_and_fast(base: str, sid: str, token: str) -> tuple[int, int, dict, list]:
    ctl = f"ws://{base}/ws/sessions/{sid}?token={token}"
    view = f"ws://{base}/ws/sessions/{sid}"
    async with websockets.connect(view, max_size=None, max_queue=1) as slow, \
            websockets.connect(ctl, max_size=None) as fast:
        # at max speed the stream outruns the socket buffers of a client that reads nothing
        await fast.send(json.dumps({"type": "speed", "id": 1, "speed": "max"}))
        await fast.send(json.dumps({"type": "mode", "id": 2, "mode": "OPERATE"}))
        n_fast = 0
        t0 = time.monotonic()
        peak = {"queued": 0}
        while time.monotonic() - t0 < 4.0:      # the slow client reads nothing meanwhile
            msg = await asyncio.wait_for(fast.recv(), 5)
            if isinstance(msg, bytes):
                n_fast += 1
            if n_fast % 20 == 0:
                st = httpx.get(f"http://{base}/api/sessions/{sid}").json()
                peak["queued"] = max([peak["queued"]] + [c["queued_bytes"]
                                                          for c in st["clients"]])
        # now the slow one reads: it is told what it missed
        seen = []
        t1 = time.monotonic()
        while time.monotonic() - t1 < 30:    # what the socket buffers held comes first
            msg = await asyncio.wait_for(slow.recv(), 5)
            if isinstance(msg, str):
                seen.append(json.loads(msg))
                if seen[-1]["type"] == "gap":
                    break
        return n_fast, int(4.0 * 30), peak, seen


def test_a_stalled_client_does_not_delay_a_fast_one(server: str) -> None:
    s = _create(server, "pescara")
    n_fast, expected, peak, seen = asyncio.run(_slow_and_fast(server, s["id"], s["token"]))
    assert n_fast >= 0.8 * expected            # the fast client got (nearly) every frame
    assert peak["queued"] <= 64 * 1024         # the stalled one's queue stayed under its cap
    gaps = [m for m in seen if m["type"] == "gap"]
    assert gaps and gaps[0]["frames_dropped"] > 0 and gaps[0]["t_to"] > gaps[0]["t_from"]


async def _settings_seen_by_viewer(base: str, s: dict) -> tuple[dict, dict, dict]:
    async def until_settings(ws: websockets.ClientConnection) -> dict:
        while True:
            msg = await asyncio.wait_for(ws.recv(), 20)
            if isinstance(msg, str) and json.loads(msg)["type"] == "settings":
                return json.loads(msg)

    ctl_url = f"ws://{base}/ws/sessions/{s['id']}?token={s['token']}"
    async with websockets.connect(ctl_url, max_size=None) as ctl, \
            websockets.connect(f"ws://{base}/ws/sessions/{s['viewer']}", max_size=None) as view:
        await ctl.recv()
        hello = json.loads(await view.recv())
        await ctl.send(json.dumps({"type": "set", "id": 1, "values": {
            "P14.1": 0.5, "fuel_energy": "40000 ft*lbf"}}))
        by_set = await until_settings(view)
        r = httpx.put(f"http://{base}/api/sessions/{s['id']}/settings",
                      json={"values": {"P16": 0.3}}, headers={"X-Session-Token": s["token"]})
        assert r.status_code == 200
        by_rest = await until_settings(view)
    return hello, by_set, by_rest


def test_every_viewer_hears_each_settings_change(server: str) -> None:
    """A viewer's controls follow the controller's: each change (over the websocket or the
    REST route) reaches the viewer as a settings message with the new values."""
    s = _create(server, "pescara")
    hello, by_set, by_rest = asyncio.run(_settings_seen_by_viewer(server, s))
    params = {p["name"]: p["value"] for p in hello["settings"]["parameters"]}
    assert params["A_E"] == "0.979 ft²"          # as the thesis writes it
    assert {p["name"]: p["setting"] for p in by_set["pots"]}["P14.1"] == 0.5
    assert {p["name"]: p["value"] for p in by_set["parameters"]}["fuel_energy"] == \
        "40000 ft·lbf"
    assert {p["name"]: p["setting"] for p in by_rest["pots"]}["P16"] == 0.3
