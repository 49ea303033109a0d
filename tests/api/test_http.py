"""The HTTP API with Starlette's TestClient: routes, validation, limits."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from beac.analysis.runs import run_patch
from beac.api.app import create_app
from beac.api.settings import ServerSettings

LOCAL = "http://127.0.0.1"
"""TestClient's base URL: a Host this server answers to."""


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    store = tmp_path_factory.mktemp("store")
    with TestClient(create_app(ServerSettings(max_sessions=2, store_dir=store)),
                    base_url=LOCAL) as c:
        yield c


def test_healthz_and_docs(client: TestClient) -> None:
    r = client.get("/healthz")
    assert r.status_code == 200 and r.json()["status"] == "ok"
    assert client.get("/docs").status_code == 200
    spec = client.get("/openapi.json").json()
    assert {"/api/patches", "/api/runs", "/api/sessions"} <= set(spec["paths"])


def test_healthz_says_when_the_engines_warm_up_is_over(tmp_path) -> None:
    """Before the server's start (its lifespan) the warm-up has not run: "warming"; once
    it has loaded the kernel and compiled pescara, "ready", and pescara is compiled."""
    from beac.jobs.points import _compiled

    app = create_app(ServerSettings(store_dir=tmp_path))
    assert TestClient(app, base_url=LOCAL).get("/healthz").json()["engine"] == "warming"
    _compiled.cache_clear()
    with TestClient(app, base_url=LOCAL) as c:
        assert app.state.engine_warm.wait(120), "the warm-up did not end"
        assert c.get("/healthz").json()["engine"] == "ready"
    assert _compiled.cache_info().currsize >= 1      # the warm-up's pescara


def test_patches_list_and_detail(client: TestClient) -> None:
    listed = {p["id"]: p for p in client.get("/api/patches").json()}
    assert listed["pescara"]["figure"] == "27"
    assert listed["fig06_mass_spring"]["group"] == "basics"
    d = client.get("/api/patches/pescara").json()
    pots = {p["name"]: p for p in d["pots"]}
    assert pots["P14.1"]["setting"] == pytest.approx(0.6542, abs=1e-4)
    assert "A_E" in pots["P14.1"]["expression"]
    params = {p["name"]: p for p in d["parameters"]}
    assert params["fuel_energy"]["value"] == "44000 ft * lbf"
    chans = {c["name"]: c for c in d["channels"]}
    assert chans["x"]["unit"] == "in" and chans["x"]["per_volt"] == pytest.approx(0.5)
    assert d["alpha_t"] == 100 and "R1" in d["relays"] and "A14" in d["amplifiers"]


@pytest.mark.parametrize("path", ["/api/patches/nope", "/api/patches/parts", "/api/patches/..%2f",
                                  "/api/sessions/nope"])
def test_unknown_things_are_404(client: TestClient, path: str) -> None:
    assert client.get(path).status_code == 404


def test_a_batch_run_matches_the_engine(client: TestClient) -> None:
    r = client.post("/api/runs", json={"patch": "fig06_mass_spring", "until": 5,
                                       "settings": {"P1": 0.5}})
    assert r.status_code == 202, r.text
    job = client.get(f"/api/runs/{r.json()['id']}", params={"wait": 60}).json()
    assert job["status"] == "done" and job["progress"] == 1.0
    data = client.get(f"/api/runs/{job['id']}/result.json", params={"points": 101}).json()
    direct = run_patch("fig06_mass_spring", {"P1": 0.5}, until=5.0)
    assert data["final"]["channels"]["xi"]["value"] == pytest.approx(
        float(direct.channel("xi")[-1]), rel=1e-12)
    assert len(data["traces"]["t_computer"]) == 101
    assert data["traces"]["xi"]["unit"] == "ft"
    assert data["metrics"]["frequency"]["computer_hz"] == pytest.approx(
        direct.metrics()["frequency"]["computer_hz"])


@pytest.mark.parametrize("body, field", [
    ({"patch": "fig06_mass_spring", "settings": {"P1": 1.5}}, "P1"),
    ({"patch": "fig06_mass_spring", "settings": {"v": "3 furlongs"}}, "v"),
    ({"patch": "fig06_mass_spring", "settings": {"Pzz": 1}}, "Pzz"),
    ({"patch": "fig06_mass_spring", "until": -1}, "until"),
    ({"patch": "fig06_mass_spring", "until": 1e9}, "until"),
    ({"patch": "fig06_mass_spring", "until": 100, "sample_dt": 1e-6}, "sample_dt"),
    ({"patch": "fig06_mass_spring", "bogus": 1}, "bogus"),
    ({"settings": {}}, "patch"),
])
def test_bad_runs_are_422_with_the_field(client: TestClient, body: dict, field: str) -> None:
    r = client.post("/api/runs", json=body)
    assert r.status_code == 422, r.text
    assert any(field in [str(x) for x in d["loc"]] for d in r.json()["detail"])


def test_sessions_create_get_delete_and_the_cap(client: TestClient) -> None:
    r = client.post("/api/sessions", json={"patch": "pescara", "settings": {"P_b0": "300 psi"}})
    assert r.status_code == 201
    s = r.json()
    assert s["mode"] == "RESET" and len(s["token"]) > 20
    st = client.get(f"/api/sessions/{s['id']}").json()
    assert st["patch"] == "pescara" and st["t_computer"] == 0.0 and st["relays"]["R1"] is False
    second = client.post("/api/sessions", json={"patch": "fig06_mass_spring"}).json()
    full = client.post("/api/sessions", json={"patch": "fig06_mass_spring"})
    assert full.status_code == 503 and "sessions are in use" in full.json()["detail"]
    assert client.delete(f"/api/sessions/{s['id']}").status_code == 403     # no token
    assert client.delete(f"/api/sessions/{s['viewer']}",
                         headers={"X-Session-Token": s["token"]}).status_code == 404
    assert client.delete(f"/api/sessions/{s['id']}",
                         headers={"X-Session-Token": s["token"]}).status_code == 204
    assert client.get(f"/api/sessions/{s['id']}").status_code == 404
    assert client.delete(f"/api/sessions/{second['id']}",
                         headers={"X-Session-Token": second["token"]}).status_code == 204
    bad = client.post("/api/sessions", json={"patch": "pescara", "settings": {"P14.1": 2}})
    assert bad.status_code == 422


def test_serve_binds_loopback_by_default() -> None:
    assert ServerSettings().host == "127.0.0.1"


def test_the_web_folder_is_served_at_the_root(client: TestClient) -> None:
    r = client.get("/")
    assert r.status_code == 200 and "BEAC console" in r.text and "console.js" in r.text
    js = client.get("/vendor/plotly.min.js")
    assert js.status_code == 200 and len(js.content) > 1_000_000      # from the package
    assert client.get("/healthz").json()["status"] == "ok"     # routes win over files
