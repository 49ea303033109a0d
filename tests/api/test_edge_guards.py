"""The edge of the server: which hosts and origins it answers, body sizes, roles."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from beac.api.app import create_app
from beac.api.guards import Bucket, HostPolicy, is_loopback
from beac.api.settings import ServerSettings


@pytest.mark.parametrize("host, loop", [
    ("127.0.0.1", True), ("127.8.9.10", True), ("::1", True), ("[::1]", True),
    ("localhost", True), ("LOCALHOST.", True), ("127.attacker.example", False),
    ("localhost.attacker.example", False), ("0.0.0.0", False), ("10.0.0.1", False),
    ("::ffff:127.0.0.1", False), ("", False)])
def test_loopback_is_an_address_not_a_prefix(host: str, loop: bool) -> None:
    assert is_loopback(host) is loop


def test_the_host_policy() -> None:
    p = HostPolicy(["beac.school.example"], ["https://portal.school.example"], "0.0.0.0")
    assert p.host_ok("127.0.0.1:8000") and p.host_ok("[::1]:8000") and p.host_ok("localhost")
    assert p.host_ok("beac.school.example:8000") and p.host_ok("BEAC.school.example")
    assert not p.host_ok("evil.example") and not p.host_ok(None)
    assert not p.host_ok("127.attacker.example:8000")
    assert p.origin_ok("http://127.0.0.1:8000") and p.origin_ok("https://portal.school.example/")
    assert not p.origin_ok("http://evil.example") and not p.origin_ok("null")
    assert not p.origin_ok("file://") and not p.origin_ok("http://127.attacker.example")
    # bound to one address: that address is allowed as a host
    assert HostPolicy([], [], "192.0.2.7").host_ok("192.0.2.7:8000")
    assert HostPolicy(["*"], [], "0.0.0.0").host_ok("anything.example")


def test_a_bucket_allows_its_burst_then_its_rate() -> None:
    b = Bucket(rate=10.0, burst=5.0)
    assert sum(b.take() for _ in range(20)) == 5
    b.stamp -= 0.5                                # half a second later: five more
    assert sum(b.take() for _ in range(20)) == 5


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> TestClient:
    cfg = ServerSettings(store_dir=tmp_path_factory.mktemp("store"), max_body_bytes=4096,
                         sessions_per_minute=3, max_sessions=8)
    return TestClient(create_app(cfg), base_url="http://127.0.0.1:8000")


def test_a_rebound_host_gets_421_and_a_foreign_origin_403(client: TestClient) -> None:
    r = client.get("/api/patches", headers={"Host": "evil.example"})
    assert r.status_code == 421 and "BEAC_ALLOWED_HOSTS" in r.json()["detail"]
    r = client.post("/api/runs", json={"patch": "fig06_mass_spring"},
                    headers={"Origin": "http://evil.example"})
    assert r.status_code == 403 and "BEAC_ALLOWED_ORIGINS" in r.json()["detail"]
    # a read from a foreign page is harmless and the same-origin console is fine
    assert client.get("/api/patches", headers={"Origin": "http://evil.example"}).status_code \
        == 200
    assert client.get("/healthz", headers={"Origin": "http://127.0.0.1:8000"}).status_code \
        == 200


def test_bodies_over_the_limit_get_413(client: TestClient) -> None:
    r = client.post("/api/runs", content=b"{" + b" " * 5000 + b"}",
                    headers={"content-type": "application/json"})
    assert r.status_code == 413 and "BEAC_MAX_BODY_BYTES" in r.json()["detail"]

    def chunks():                                  # no Content-Length: counted as it comes
        for _ in range(10):
            yield b" " * 1000
    r = client.post("/api/runs", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413


def test_a_viewer_id_only_watches(client: TestClient) -> None:
    s = client.post("/api/sessions", json={"patch": "fig06_mass_spring"}).json()
    assert client.get(f"/api/sessions/{s['viewer']}").json()["patch"] == "fig06_mass_spring"
    tok = {"X-Session-Token": s["token"]}
    for method, path in [("DELETE", ""), ("POST", "/report"), ("POST", "/disconnect")]:
        assert client.request(method, f"/api/sessions/{s['viewer']}{path}",
                              headers=tok).status_code == 404
        assert client.request(method, f"/api/sessions/{s['id']}{path}").status_code == 403
        assert client.request(method, f"/api/sessions/{s['id']}{path}",
                              headers={"X-Session-Token": "forged"}).status_code == 403
    r = client.put(f"/api/sessions/{s['id']}/settings", json={"values": {"P1": 0.7}},
                   headers=tok)
    assert r.status_code == 200 and r.json()["pots"]["P1"] == pytest.approx(0.7)
    assert client.get(f"/api/sessions/{s['id']}").json()["pots"]["P1"] == pytest.approx(0.7)
    r = client.put(f"/api/sessions/{s['id']}/settings", json={"values": {"P1": 1.5}},
                   headers=tok)
    assert r.status_code == 422 and "P1" in r.json()["detail"][0]["loc"]


def test_session_creation_is_rate_limited_per_address(client: TestClient) -> None:
    codes = [client.post("/api/sessions", json={"patch": "fig06_mass_spring"}).status_code
             for _ in range(6)]
    assert 429 in codes
    r = client.post("/api/sessions", json={"patch": "fig06_mass_spring"})
    assert r.status_code == 429 and int(r.headers["Retry-After"]) >= 1


def test_a_lone_surrogate_is_echoed_escaped(client: TestClient) -> None:
    body = b'{"patch": "fig06_mass_spring", "outputs": ["\\ud800"]}'
    r = client.post("/api/runs", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422 and "\\ud800" in r.text
