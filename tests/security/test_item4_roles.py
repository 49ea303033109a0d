"""Item 4: a viewer can only watch.  The session-changing REST routes need the
controller's X-Session-Token, the viewer id is never accepted for them, the controller
always has a slot, watched-only sessions expire, and creation is rate-limited."""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable
from typing import Any

import httpx
import pytest
import websockets
from secutil import (
    Server,
    create_session,
    delete_session,
    healthz_watch,
    own_server,
    ws_open,
)

pytestmark = pytest.mark.timeout(90)

ROUTES: list[tuple[str, str, dict[str, Any] | None]] = [
    ("DELETE", "", None),
    ("POST", "/report", None),
    ("POST", "/disconnect", None),
    ("PUT", "/settings", {"values": {"m": "2 slug"}}),
]


def _call(srv: Server, method: str, sid: str, tail: str, body: dict[str, Any] | None,
          token: str | None) -> httpx.Response:
    headers = {} if token is None else {"X-Session-Token": token}
    return httpx.request(method, f"{srv.http}/api/sessions/{sid}{tail}", json=body,
                         headers=headers, timeout=10)


def test_session_creation_gives_a_separate_viewer_id(server: Server) -> None:
    s = create_session(server)
    try:
        assert isinstance(s.get("viewer"), str) and s["viewer"] not in (s["id"], s["token"]), s
        r = httpx.get(f"{server.http}/api/sessions/{s['viewer']}", timeout=10)
        assert r.status_code == 200, r.text
    finally:
        delete_session(server, s)


@pytest.mark.parametrize("method,tail,body", ROUTES, ids=[f"{m} {t or '/'}" for m, t, _ in ROUTES])
def test_session_routes_refuse_without_the_token(server: Server, method: str, tail: str,
                                                 body: dict[str, Any] | None) -> None:
    s = create_session(server)
    try:
        with healthz_watch(server):
            none = _call(server, method, s["id"], tail, body, None)
            wrong = _call(server, method, s["id"], tail, body, "x" * 32)
            # the viewer link's id (today the viewer link carries the session id)
            viewer = s.get("viewer") or s["id"]
            as_viewer = _call(server, method, viewer, tail, body, None)
        assert none.status_code == 403, f"no token: {none.status_code} {none.text[:200]}"
        assert wrong.status_code == 403, f"wrong token: {wrong.status_code} {wrong.text[:200]}"
        assert as_viewer.status_code in (403, 404), \
            f"viewer id: {as_viewer.status_code} {as_viewer.text[:200]}"
        assert httpx.get(f"{server.http}/api/sessions/{s['id']}", timeout=10).status_code == 200
        ok = _call(server, method, s["id"], tail, body, s["token"])
        assert ok.status_code < 400, f"with the token: {ok.status_code} {ok.text[:200]}"
    finally:
        delete_session(server, s)


def test_controller_gets_in_after_the_viewers_filled_the_session(server: Server) -> None:
    s = create_session(server)
    viewer = s.get("viewer") or s["id"]

    async def crowd() -> tuple[str, int | None, int]:
        opened = []
        try:
            for _ in range(64):          # max_clients_per_session is 64 by default
                out = await ws_open(server, f"/ws/sessions/{viewer}", timeout=5, keep=True)
                if out.kind == "hello":
                    opened.append(out.ws)
            ctl = await ws_open(server, f"/ws/sessions/{s['id']}?token={s['token']}", timeout=5)
            role = ctl.hello["role"] if ctl.hello else ctl.kind
            return role, ctl.code, len(opened)
        finally:
            for ws in opened:
                await ws.close()

    try:
        with healthz_watch(server):
            role, code, n = asyncio.run(crowd())
            assert n <= 63, f"{n} viewers were let in: the controller's slot is gone"
            assert role == "controller", f"after {n} viewers the controller got {role} ({code})"
    finally:
        delete_session(server, s)


def test_sessions_watched_only_by_viewers_expire(store_env: Callable[..., dict[str, str]]
                                                  ) -> None:
    with own_server(store_env(BEAC_SESSION_IDLE_S="2",
                              BEAC_MAX_SESSIONS_PER_ADDRESS="50")) as srv:
        s = create_session(srv)
        viewer = s.get("viewer") or s["id"]

        async def watch() -> int:
            """The session's status code after 5 s (2.5 idle limits) watched by a viewer,
            asked while the viewer is still connected; meanwhile another session is
            made, so that the server's store is busy as it would be in a classroom."""
            out = await ws_open(srv, f"/ws/sessions/{viewer}", timeout=5, keep=True)
            assert out.kind == "hello", out
            end = time.monotonic() + 5.0
            try:
                while time.monotonic() < end:
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(out.ws.recv(), 0.5)
                    await asyncio.to_thread(create_session, srv)
            except websockets.ConnectionClosed:   # the server closed the expired session
                pass
            try:
                return (await asyncio.to_thread(
                    httpx.get, f"{srv.http}/api/sessions/{s['id']}", timeout=10)).status_code
            finally:
                await out.ws.close()

        code = asyncio.run(watch())
        assert code == 404, f"after 5 s watched only by a viewer: {code}"


def test_session_creation_is_rate_limited_per_address(
        store_env: Callable[..., dict[str, str]]) -> None:
    with own_server(store_env(BEAC_MAX_SESSIONS="1000")) as srv, healthz_watch(srv):
        codes = []
        retry_after = None
        for _ in range(60):
            r = httpx.post(f"{srv.http}/api/sessions", json={"patch": "fig06_mass_spring"},
                           timeout=10)
            codes.append(r.status_code)
            if r.status_code == 429:
                retry_after = r.headers.get("Retry-After")
                break
        assert 429 in codes, f"{len(codes)} creations in a row: {sorted(set(codes))}"
        assert retry_after is not None and float(retry_after) > 0
