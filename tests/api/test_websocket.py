"""The websocket protocol, in process (Starlette's TestClient)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from beac.api.app import create_app
from beac.api.settings import ServerSettings
from beac.api.stream import decode_samples


@pytest.fixture()
def client() -> TestClient:
    return TestClient(create_app(ServerSettings(allowed_hosts=["testserver"])))


def _session(client: TestClient, patch: str, **settings: object) -> dict:
    r = client.post("/api/sessions", json={"patch": patch, "settings": settings})
    assert r.status_code == 201, r.text
    return r.json()


def _until(ws, pred, limit: int = 5000):
    """Read messages until ``pred(msg)`` is true; binary frames are decoded."""
    for _ in range(limit):
        m = ws.receive()
        if m.get("bytes") is not None:
            msg = {"type": "samples", "frame": decode_samples(m["bytes"])}
        else:
            msg = json.loads(m["text"])
        if pred(msg):
            return msg
    raise AssertionError("message not seen")


def test_hello_describes_the_session(client: TestClient) -> None:
    s = _session(client, "pescara")
    with client.websocket_connect(f"/ws/sessions/{s['id']}?token={s['token']}") as ws:
        hello = json.loads(ws.receive_text())
        assert hello["type"] == "hello" and hello["role"] == "controller"
        assert hello["patch"]["id"] == "pescara"
        names = [c["name"] for c in hello["channels"]]
        assert {"x", "P_E", "P_C", "P_b"} <= set(names)
        assert hello["time_bases"]["alpha_t"] == 100
        pots = {p["name"]: p["setting"] for p in hello["pots"]}
        assert pots["P14.1"] == pytest.approx(0.6542, abs=1e-4)
        assert hello["frame"]["header_bytes"] == 36 and "R1" in hello["relays"]
        state = _until(ws, lambda m: m["type"] == "state")
        assert state["mode"] == "RESET" and state["t_computer"] == 0.0
    with client.websocket_connect(f"/ws/sessions/{s['id']}") as ws:
        assert json.loads(ws.receive_text())["role"] == "viewer"


def test_hello_carries_the_declared_check_curve(client: TestClient) -> None:
    """fig09 declares P_E x^k = P_p x_p^k (Fig. 10's plotted points), sent in volts."""
    s = _session(client, "fig09_isentropic")
    with client.websocket_connect(f"/ws/sessions/{s['id']}") as ws:
        check = json.loads(ws.receive_text())["check_curve"]
    x = np.array(check["x"]) * 0.5            # in (0.5 in/V)
    p = np.array(check["y"]) * 30.0           # psi (30 psi/V)
    assert np.allclose(p * x ** 1.4, 30.0 * 15.0 ** 1.4, rtol=1e-12)
    assert len(x) > 20


def test_samples_stream_and_a_pot_change_applies_from_its_ack(client: TestClient) -> None:
    """fig09: after P_p is raised the held pressure (x > x_p) is the new P_p."""
    s = _session(client, "fig09_isentropic")
    with client.websocket_connect(f"/ws/sessions/{s['id']}?token={s['token']}") as ws:
        hello = json.loads(ws.receive_text())
        idx = {c["name"]: c for c in hello["channels"]}
        ws.send_text(json.dumps({"type": "speed", "id": 1, "speed": "max"}))
        ws.send_text(json.dumps({"type": "mode", "id": 2, "mode": "OPERATE"}))
        _until(ws, lambda m: m.get("type") == "ack" and m["id"] == 2)
        first = _until(ws, lambda m: m["type"] == "samples")
        meta, data = first["frame"]
        assert data.shape[1] == len(hello["channels"]) and meta["dt"] > 0
        ws.send_text(json.dumps({"type": "set", "id": 3, "values": {"P_p": "45 psi"}}))
        ack = _until(ws, lambda m: m.get("type") == "ack" and m["id"] == 3)
        t_a = ack["applies_from"]
        P = idx["P_E"]
        x = idx["x"]
        seen = []
        while not seen or seen[-1][0] < t_a + 2.5:
            meta, data = _until(ws, lambda m: m["type"] == "samples")["frame"]
            t = meta["t0"] + meta["dt"] * np.arange(len(data))
            seen.append((t[-1], t, data))
        t = np.concatenate([a[1] for a in seen])
        d = np.concatenate([a[2] for a in seen])
        pe = d[:, P["index"]] * P["per_volt"]
        xx = d[:, x["index"]] * x["per_volt"]
        late = (t > t_a + 1.0) & (xx > 15.5)       # held by the IC relay after the change
        assert late.any() and np.allclose(pe[late], 45.0, rtol=1e-6)
        before = (t <= t_a) & (xx > 15.5)
        if before.any():
            assert np.allclose(pe[before], 30.0, rtol=1e-6)


def test_a_viewer_cannot_control_and_garbage_gets_errors(client: TestClient) -> None:
    s = _session(client, "fig06_mass_spring")
    with client.websocket_connect(f"/ws/sessions/{s['id']}") as ws:
        ws.receive_text()
        ws.send_text(json.dumps({"type": "set", "id": 7, "values": {"P1": 0.9}}))
        err = _until(ws, lambda m: m["type"] == "error")
        assert err["id"] == 7 and "only watches" in err["message"]
        for bad, words in [("{nope", "not JSON"), ("[1, 2]", "JSON object"),
                           (json.dumps({"type": 5}), "JSON object"),
                           ("x" * 20000, "longer than"),
                           (json.dumps({"type": "launch"}), "unknown message type")]:
            ws.send_text(bad)
            assert words in _until(ws, lambda m: m["type"] == "error")["message"]
        ws.send_bytes(b"\x00\x01")
        assert "JSON text" in _until(ws, lambda m: m["type"] == "error")["message"]
        ws.send_text(json.dumps({"type": "ping", "id": 9}))
        assert _until(ws, lambda m: m["type"] == "pong")["id"] == 9
    assert client.get(f"/api/sessions/{s['id']}").json()["pots"]["P1"] == pytest.approx(0.4)


def test_bad_controls_are_refused_with_the_field(client: TestClient) -> None:
    s = _session(client, "fig06_mass_spring")
    with client.websocket_connect(f"/ws/sessions/{s['id']}?token={s['token']}") as ws:
        ws.receive_text()
        for msg, field in [({"type": "set", "id": 1, "values": {"P1": 3}}, "P1"),
                           ({"type": "set", "id": 2, "values": {"v": "nan lbf*s/ft"}}, "v"),
                           ({"type": "set", "id": 3, "values": []}, "values"),
                           ({"type": "mode", "id": 4, "mode": "RUN"}, "mode"),
                           ({"type": "speed", "id": 5, "speed": -3}, "speed"),
                           ({"type": "speed", "id": 6, "speed": "fast"}, "speed"),
                           # a subnormal speed would hold the machine still for good
                           ({"type": "speed", "id": 9, "speed": 1e-320}, "speed"),
                           ({"type": "speed", "id": 10, "speed": 2e6}, "speed"),
                           ({"type": "patch", "id": 7, "patch": "../etc"}, "patch"),
                           ({"type": "patch", "id": 11, "patch": ["pescara"]}, "patch")]:
            ws.send_text(json.dumps(msg))
            err = _until(ws, lambda m: m["type"] == "error")
            assert err["id"] == msg["id"] and err["field"] == field, err
        ws.send_text(json.dumps({"type": "patch", "id": 8, "patch": "fig25_relay_driver"}))
        hello = _until(ws, lambda m: m["type"] == "hello")
        assert hello["patch"]["id"] == "fig25_relay_driver"


def test_a_patch_change_reads_no_patch_file_again(client: TestClient,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """A session's patch change takes the patch compiled once and kept, as a new session
    does: built from its files at every change (pescara's, 15 ms of the event loop), eight
    sessions of one address changing patch 19 times a second held /healthz back 0.7 s
    (median) to 4 s.  Back on a patch, the machine is fresh: RESET, at t = 0, with the
    patch's own pots."""
    from beac.engine import patch as patch_module

    loads: list[str] = []
    real = patch_module.load_patch
    monkeypatch.setattr(patch_module, "load_patch",
                        lambda ref: loads.append(str(ref)) or real(ref))
    s = _session(client, "fig06_mass_spring")
    with client.websocket_connect(f"/ws/sessions/{s['id']}?token={s['token']}") as ws:
        ws.receive_text()
        for k, pid in enumerate(["fig25_relay_driver", "fig06_mass_spring"] * 3):
            ws.send_text(json.dumps({"type": "patch", "id": k, "patch": pid}))
            hello = _until(ws, lambda m: m["type"] == "hello")
            assert hello["patch"]["id"] == pid and hello["mode"] == "RESET"
        pots = {p["name"]: p["setting"] for p in hello["pots"]}
        state = _until(ws, lambda m: m["type"] == "state")
        assert state["t_computer"] == 0.0
    # each patch read at most once (none, if an earlier test compiled it in this process)
    assert len(loads) == len(set(loads)) <= 2, loads
    fresh = client.get(f"/api/sessions/{_session(client, 'fig06_mass_spring')['id']}").json()
    assert pots == pytest.approx(fresh["pots"])


def test_wrong_token_and_unknown_session_are_refused(client: TestClient) -> None:
    s = _session(client, "fig06_mass_spring")
    from starlette.websockets import WebSocketDisconnect
    with pytest.raises(WebSocketDisconnect) as exc, \
            client.websocket_connect(f"/ws/sessions/{s['id']}?token=forged") as ws:
        ws.receive_text()
    assert exc.value.code == 4403
    with pytest.raises(WebSocketDisconnect) as exc, \
            client.websocket_connect("/ws/sessions/nope") as ws:
        ws.receive_text()
    assert exc.value.code == 4404
    with pytest.raises(WebSocketDisconnect) as exc, client.websocket_connect(
            f"/ws/sessions/{s['id']}", headers={"origin": "http://evil.example"}) as ws:
        ws.receive_text()
    assert exc.value.code == 4403


def test_disconnect_mid_stream_leaves_no_task_running(client: TestClient) -> None:
    s = _session(client, "pescara")
    with client.websocket_connect(f"/ws/sessions/{s['id']}?token={s['token']}") as ws:
        ws.receive_text()
        ws.send_text(json.dumps({"type": "mode", "id": 1, "mode": "OPERATE"}))
        _until(ws, lambda m: m["type"] == "samples")
        assert client.get(f"/api/sessions/{s['id']}").json()["streaming"] is True
    st = client.get(f"/api/sessions/{s['id']}").json()
    assert st["streaming"] is False and st["clients"] == []
    assert st["t_computer"] > 0          # the machine keeps its state for the next client


def test_a_client_that_reads_nothing_holds_a_bounded_queue() -> None:
    """A viewer that never reads, while its controller changes patch and settings as fast
    as it may: a hello supersedes what was queued of the session before it (but acks and
    errors), a settings message or a state the queued one, and of acks and errors the
    newest SMALL_QUEUED wait.  (Hellos, acks and errors were always kept: 30 such viewers
    of a session grew the server by 1.3 MB a second once their sockets were full.)"""
    from beac.api.stream import SMALL_QUEUED, Client, Encoded, Framed, _queued_bytes

    c = Client(None, False, 1 << 20)                    # type: ignore[arg-type]
    frame = Framed(b"\0" * 4096, [{"t": 0.0}])
    for k in range(3000):
        c.push("samples", frame, (k, k + 1))
        c.push("events", Encoded('{"type": "events", "events": [{}]}', 1))
        c.push("hello", {"type": "hello", "n": k})
        c.push("settings", {"type": "settings", "n": k})
        c.push("state", {"type": "state", "n": k})
        c.push("ack", {"type": "ack", "id": k})
        c.push("error", {"type": "error", "id": k})
    kinds = [k for k, _ in c.queue]
    assert len(kinds) == SMALL_QUEUED + 3
    # the newest acks and errors, in order, then what came after the last hello
    pairs = (SMALL_QUEUED - 2) // 2                     # before the last hello
    assert [p["id"] for k, p in c.queue if k in ("ack", "error")] == \
        [k for k in range(2999 - pairs, 2999) for _ in (0, 1)] + [2999, 2999]
    assert kinds[-5:] == ["hello", "settings", "state", "ack", "error"]
    assert all(p["n"] == 2999 for k, p in c.queue if k in ("hello", "settings", "state"))
    assert c.queued_bytes == sum(_queued_bytes(*m) for m in c.queue)
    assert c.gap_from is None and c.events_dropped == 0


def test_a_runner_cancelled_mid_chunk_keeps_the_lock_until_its_thread_returns() -> None:
    """The last client leaving cancels the session's runner, but not the thread computing
    its chunk (a kernel call cannot be stopped): the session's lock is kept until the
    thread returns, so that a reconnect's controls or a PUT .../settings never change
    the machine while the kernel computes on its arrays.  (The cancel used to let go of
    the lock at once.)"""
    import asyncio
    import threading
    import time
    from types import SimpleNamespace

    from beac.api.stream import Client, Live
    from beac.engine.machine import Machine

    async def main() -> tuple[list[float], float, bool]:
        m = Machine("fig06_mass_spring", mode="OPERATE")
        entered, returned = threading.Event(), []
        real = m.run_until

        def slow(t: float):                          # a chunk that takes 0.3 s
            entered.set()
            time.sleep(0.3)
            returned.append(time.monotonic())
            return real(t)

        m.run_until = slow                           # type: ignore[method-assign]
        session = SimpleNamespace(machine=m, lock=asyncio.Lock(), id="s", viewer="v",
                                  touch=lambda: None)
        live = Live(session, ServerSettings(allowed_hosts=["testserver"]))
        client = Client(None, True, 1 << 20)         # type: ignore[arg-type]
        live.attach(client)
        while not entered.is_set():
            await asyncio.sleep(0.005)
        await live.detach(client)
        return returned, time.monotonic(), session.lock.locked()

    returned, detached, locked = asyncio.run(main())
    assert returned and returned[0] <= detached, (returned, detached)
    assert not locked
