"""Item 5: DNS rebinding.  A foreign Host gets 421 (REST) or a refused websocket, a foreign
Origin on a state-changing request gets 403, and loopback is decided by address."""

from __future__ import annotations

import asyncio
from typing import Any

import httpx
import pytest
from secutil import Server, create_session, delete_session, healthz_watch, ws_open

from beac.api.settings import ServerSettings

pytestmark = pytest.mark.timeout(60)
RUN = {"patch": "fig06_mass_spring", "until": 1}


@pytest.mark.parametrize("host", ["evil.example", "127.attacker.example"])
def test_foreign_host_gets_421(server: Server, host: str) -> None:
    port = server.base.rsplit(":", 1)[1]
    with healthz_watch(server):
        for method, path, body in [("GET", "/api/patches", None), ("POST", "/api/runs", RUN),
                                   ("POST", "/api/sessions", {"patch": "fig06_mass_spring"})]:
            r = httpx.request(method, f"{server.http}{path}", json=body, timeout=10,
                              headers={"Host": f"{host}:{port}",
                                       "Origin": f"http://{host}:{port}"})
            assert r.status_code == 421, f"{method} {path} with Host {host}: {r.status_code}"


def test_loopback_hosts_are_allowed(server: Server) -> None:
    port = server.base.rsplit(":", 1)[1]
    for host in ("127.0.0.1", "localhost"):
        r = httpx.get(f"{server.http}/api/patches", headers={"Host": f"{host}:{port}"},
                      timeout=10)
        assert r.status_code == 200, f"Host {host}: {r.status_code}"


def test_foreign_host_is_refused_on_the_websocket(server: Server) -> None:
    s = create_session(server)
    port = server.base.rsplit(":", 1)[1]
    try:
        out = asyncio.run(ws_open(server, f"/ws/sessions/{s['id']}?token={s['token']}",
                                  host=f"evil.example:{port}",
                                  origin=f"http://evil.example:{port}"))
        assert out.kind != "hello", "a rebinding page got the controller's stream"
        assert (out.kind, out.code) in {("close", 4403), ("http", 421)}, out
    finally:
        delete_session(server, s)


@pytest.mark.parametrize("path,body", [("/api/runs", RUN),
                                       ("/api/sessions", {"patch": "fig06_mass_spring"})])
def test_foreign_origin_on_a_post_gets_403(server: Server, path: str, body: dict[str, Any]) -> None:
    with healthz_watch(server):
        r = httpx.post(f"{server.http}{path}", json=body, timeout=10,
                       headers={"Origin": "http://evil.example"})
    assert r.status_code == 403, f"POST {path} from Origin evil.example: {r.status_code}"


def test_own_origin_on_a_post_is_accepted(server: Server) -> None:
    r = httpx.post(f"{server.http}/api/sessions", json={"patch": "fig06_mass_spring"},
                   timeout=10, headers={"Origin": server.http})
    assert r.status_code == 201, r.text
    delete_session(server, r.json())


@pytest.mark.parametrize("host,loopback", [
    ("127.0.0.1", True), ("127.9.8.7", True), ("::1", True), ("localhost", True),
    ("127.attacker.example", False), ("127.0.0.1.nip.io", False), ("0.0.0.0", False),
    ("192.168.1.10", False), ("example.org", False),
])
def test_loopback_is_decided_by_address(host: str, loopback: bool) -> None:
    assert ServerSettings(host=host).loopback is loopback
