"""Item 9: refused websocket handshakes arrive as close codes, ``sample_dt: 0`` is
refused, long numbers are shortened in messages, the OpenAPI documents the error
statuses, and with user keys each key sees and cancels only its own jobs."""

from __future__ import annotations

import asyncio
import re
from collections.abc import Callable, Iterator

import httpx
import pytest
from secutil import Server, create_session, delete_session, healthz_watch, own_server, ws_open

pytestmark = pytest.mark.timeout(60)

ADMIN = "admin-key-0123456789abcdef"
KEY_A = "user-key-a-0123456789abcdef"
KEY_B = "user-key-b-0123456789abcdef"


def test_unknown_session_is_a_4404_close(server: Server) -> None:
    out = asyncio.run(ws_open(server, "/ws/sessions/no_such_session"))
    assert (out.kind, out.code) == ("close", 4404), out


def test_wrong_token_is_a_4403_close(server: Server) -> None:
    s = create_session(server)
    try:
        out = asyncio.run(ws_open(server, f"/ws/sessions/{s['id']}?token={'x' * 32}"))
        assert (out.kind, out.code) == ("close", 4403), out
    finally:
        delete_session(server, s)


def test_foreign_origin_is_a_4403_close(server: Server) -> None:
    s = create_session(server)
    try:
        out = asyncio.run(ws_open(server, f"/ws/sessions/{s['id']}",
                                  origin="http://evil.example"))
        assert (out.kind, out.code) == ("close", 4403), out
    finally:
        delete_session(server, s)


def test_a_full_session_is_a_4429_close(store_env: Callable[..., dict[str, str]]) -> None:
    with own_server(store_env(BEAC_MAX_CLIENTS_PER_SESSION="2")) as srv:
        s = create_session(srv)
        viewer = s.get("viewer") or s["id"]

        async def fill() -> tuple[str, int | None]:
            first = await ws_open(srv, f"/ws/sessions/{viewer}", keep=True)
            second = await ws_open(srv, f"/ws/sessions/{viewer}", keep=True)
            for o in (first, second):
                if o.ws is not None:
                    await o.ws.close()
            assert first.kind == "hello", first
            return second.kind, second.code

        # one viewer slot: the other is the controller's
        assert asyncio.run(fill()) == ("close", 4429)


def test_sample_dt_zero_is_refused(server: Server) -> None:
    r = httpx.post(f"{server.http}/api/runs", timeout=15,
                   json={"patch": "fig06_mass_spring", "until": 1, "sample_dt": 0})
    assert r.status_code == 422, f"{r.status_code} {r.text[:300]}"
    assert "sample_dt" in r.text


DIGITS = "".join(str((i * 7 + 3) % 10) for i in range(300)).lstrip("0")
LONG_NUMBER = {
    "run rtol": ("POST", "/api/runs",
                 '{"patch": "fig06_mass_spring", "rtol": NUM}'.replace("NUM", DIGITS)),
    "session extra field": ("POST", "/api/sessions",
                            '{"patch": "fig06_mass_spring", "until": NUM}'.replace("NUM", DIGITS)),
    "pot setting": ("POST", "/api/runs",
                    '{"patch": "fig06_mass_spring", "settings": {"P1": NUM}}'
                    .replace("NUM", DIGITS)),
    "long-poll wait": ("GET", f"/api/runs/0123456789abcdef?wait={DIGITS}", None),
}


@pytest.mark.parametrize("case", list(LONG_NUMBER))
def test_a_300_digit_number_is_not_echoed_whole(server: Server, case: str) -> None:
    method, path, body = LONG_NUMBER[case]
    with healthz_watch(server):
        r = httpx.request(method, f"{server.http}{path}", timeout=15,
                          content=None if body is None else body.encode(),
                          headers={"Content-Type": "application/json"})
    assert 400 <= r.status_code < 500, f"{r.status_code} {r.text[:300]}"
    longest = max((len(m) for m in re.findall(r"\d+", r.text)), default=0)
    assert DIGITS not in r.text and longest <= 100, \
        f"the answer repeats a {longest}-digit number: {r.text[:200]}"


# (method, path pattern with {} for a parameter, statuses it must document)
DOCUMENTED = [
    ("post", "/api/sessions", {"413", "429"}),
    ("get", "/api/sessions/{}", {"404"}),
    ("delete", "/api/sessions/{}", {"403", "404"}),
    ("post", "/api/sessions/{}/report", {"403", "404", "429"}),
    ("post", "/api/sessions/{}/disconnect", {"403", "404"}),
    ("put", "/api/sessions/{}/settings", {"403", "404", "413"}),
    ("post", "/api/runs", {"401", "409", "413", "429"}),
    ("post", "/api/sweeps", {"401", "409", "413", "429"}),
    ("get", "/api/runs/{}", {"401", "404"}),
    ("delete", "/api/runs/{}", {"401", "404"}),
    ("get", "/api/sweeps/{}", {"401", "404"}),
    ("delete", "/api/sweeps/{}", {"401", "404"}),
    ("get", "/api/runs/{}/result.json", {"401", "404", "409"}),
    ("post", "/api/render/{}", {"401", "413"}),
]


def test_openapi_documents_the_error_statuses(server: Server) -> None:
    spec = httpx.get(f"{server.http}/openapi.json", timeout=15).json()
    paths = {re.sub(r"\{[^}]*\}", "{}", p): ops for p, ops in spec["paths"].items()}
    missing = []
    for method, path, codes in DOCUMENTED:
        op = paths.get(path, {}).get(method)
        if op is None:
            missing.append(f"{method.upper()} {path}: no such operation")
            continue
        lacking = codes - set(op.get("responses", {}))
        if lacking:
            missing.append(f"{method.upper()} {path}: {sorted(lacking)}")
    assert not missing, "; ".join(missing)


@pytest.fixture(scope="module")
def keyed(store_env: Callable[..., dict[str, str]]) -> Iterator[Server]:
    """A server with an admin key and two user keys.  It binds to loopback (nothing else
    is possible in the test sandbox): the keys must be checked whenever configured."""
    with own_server(store_env(BEAC_API_KEY=ADMIN, BEAC_API_KEYS=f"{KEY_A},{KEY_B}")) as srv:
        yield srv


def test_each_user_key_sees_and_cancels_only_its_own_jobs(keyed: Server) -> None:
    srv = keyed
    def call(method: str, path: str, key: str, **kw: object) -> httpx.Response:
        return httpx.request(method, f"{srv.http}{path}", headers={"X-API-Key": key},
                             timeout=15, **kw)  # type: ignore[arg-type]

    run = {"patch": "fig06_mass_spring", "until": 1}
    a = call("POST", "/api/runs", KEY_A, json=run)
    b = call("POST", "/api/runs", KEY_B, json=run)
    assert a.status_code == 202 and b.status_code == 202, (a.text, b.text)
    ja, jb = a.json()["id"], b.json()["id"]
    assert call("GET", f"/api/runs/{ja}", KEY_B).status_code == 404
    assert call("DELETE", f"/api/runs/{ja}", KEY_B).status_code == 404
    assert call("GET", f"/api/runs/{jb}", KEY_A).status_code == 404
    listed_b = {j["id"] for j in call("GET", "/api/runs", KEY_B).json()}
    assert ja not in listed_b and jb in listed_b
    assert call("GET", f"/api/runs/{ja}", KEY_A).status_code == 200
    listed_admin = {j["id"] for j in call("GET", "/api/runs", ADMIN).json()}
    assert {ja, jb} <= listed_admin
    assert call("GET", f"/api/runs/{jb}", ADMIN).status_code == 200


def test_job_routes_need_a_key_when_keys_are_configured(keyed: Server) -> None:
    srv = keyed
    r = httpx.post(f"{srv.http}/api/runs", json={"patch": "fig06_mass_spring", "until": 1},
                   timeout=15)
    assert r.status_code == 401, f"no X-API-Key: {r.status_code}"
    r = httpx.get(f"{srv.http}/api/runs", headers={"X-API-Key": "not-a-key-0123456789"},
                  timeout=15)
    assert r.status_code == 401, f"an unknown X-API-Key: {r.status_code}"
