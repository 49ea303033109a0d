"""Batch runs and sweeps: REST, CLI, the job store's durability, Dask, bad requests.

Every sweep table is compared with the same points run one by one through
``beac run`` (the CLI's own entry point), which is the reference here.
"""

from __future__ import annotations

import json
import re
import signal
import sqlite3
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from beac.api.app import create_app
from beac.api.local import running_server, stop_group
from beac.api.settings import ServerSettings
from beac.cli import main

GRID = {"fuel_energy": {"start": 40000, "stop": 46000, "count": 3},
        "P_b0": {"start": 280, "stop": 300, "count": 2}}
UNTIL_REAL = 3.0
KEYS = ("frequency_cpm", "stroke_in", "engine_clearance_in", "bounce_clearance_in")

LOCAL = "http://127.0.0.1"
"""TestClient's base URL: a Host this server answers to."""


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    store = tmp_path_factory.mktemp("jobs")
    with TestClient(create_app(ServerSettings(store_dir=store, max_sweep_points=1000,
                                              max_active_jobs=4)), base_url=LOCAL) as c:
        yield c


def one_by_one(capsys: pytest.CaptureFixture[str], fuel: float, pb0: float) -> dict:
    assert main(["run", "pescara", "--set", f"fuel_energy={fuel!r} ft*lbf",
                 "--set", f"P_b0={pb0!r} psi", "--until-real", str(UNTIL_REAL), "--json"]) in (0, 1)
    return json.loads(capsys.readouterr().out)["metrics"]


def check_table(rows: list[dict], capsys: pytest.CaptureFixture[str]) -> None:
    fuels = np.linspace(40000, 46000, 3)
    pbs = np.linspace(280, 300, 2)
    expect = [(f, p) for f in fuels for p in pbs]
    assert [(r["fuel_energy"], r["P_b0"]) for r in rows] == [(float(f), float(p))
                                                            for f, p in expect]
    for r, (f, p) in zip(rows, expect, strict=True):
        m = one_by_one(capsys, float(f), float(p))
        assert r["state"] == m["state"]
        for k in KEYS:
            assert r[k] == pytest.approx(m[k], rel=1e-9), k


def test_rest_sweep_equals_runs_one_by_one(client: TestClient,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    r = client.post("/api/sweeps", json={"patch": "pescara", "grid": GRID,
                                         "until_real": UNTIL_REAL})
    assert r.status_code == 202, r.text
    sid = r.json()["id"]
    assert r.headers["location"] == f"/api/sweeps/{sid}"
    done = client.get(f"/api/sweeps/{sid}", params={"wait": 60, "along": "fuel_energy"}).json()
    assert done["status"] == "done" and done["n_done"] == 6 and done["progress"] == 1.0
    assert done["units"] == {"fuel_energy": "ft * lbf", "P_b0": "psi"}
    check_table(done["table"], capsys)
    ranges = {r["P_b0"]: r for r in done["steady_ranges"]}
    assert set(ranges) == {280.0, 300.0}
    csv = client.get(f"/api/sweeps/{sid}/table.csv").text.splitlines()
    assert csv[0].startswith("idx,fuel_energy,P_b0,state,frequency_cpm") and len(csv) == 7
    png = client.get(f"/api/sweeps/{sid}/plots/map.png")
    assert png.status_code == 200 and png.content[:4] == b"\x89PNG"


def test_cli_sweep_equals_runs_one_by_one(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "t.csv"
    assert main(["sweep", "pescara", "--grid", "fuel_energy=40000:46000:3",
                 "--grid", "P_b0=280:300:2", "--until-real", str(UNTIL_REAL), "--json",
                 "--out", str(out), "--workers", "2"]) == 0
    data = json.loads(capsys.readouterr().out)
    check_table(data["table"], capsys)
    assert out.read_text().count("\n") == 7


def test_idempotency_key_returns_the_same_job(client: TestClient) -> None:
    body = {"patch": "fig06_mass_spring", "until": 2}
    a = client.post("/api/runs", json=body, headers={"Idempotency-Key": "k-1"})
    b = client.post("/api/runs", json=body, headers={"Idempotency-Key": "k-1"})
    assert a.status_code == 202 and b.status_code == 200 and a.json()["id"] == b.json()["id"]
    c = client.post("/api/runs", json={**body, "until": 3}, headers={"Idempotency-Key": "k-1"})
    assert c.status_code == 409 and "different request" in c.json()["detail"]
    listed = [j["id"] for j in client.get("/api/runs").json()]
    assert listed.count(a.json()["id"]) == 1


def test_run_results_in_every_format(client: TestClient, tmp_path: Path) -> None:
    r = client.post("/api/runs", json={"patch": "fig06_mass_spring", "until": 4})
    jid = r.json()["id"]
    job = client.get(f"/api/runs/{jid}", params={"wait": 60}).json()
    assert job["status"] == "done"
    js = client.get(f"/api/runs/{jid}/result.json", params={"points": 50}).json()
    assert len(js["traces"]["t_computer"]) == 50 and js["traces"]["xi"]["unit"] == "ft"
    csv = client.get(f"/api/runs/{jid}/result.csv").text.splitlines()
    assert csv[0] == "t_computer [s],t_real [s],xi [ft],xid [ft/s]"
    npz = tmp_path / "r.npz"
    npz.write_bytes(client.get(f"/api/runs/{jid}/result.npz").content)
    with np.load(npz) as z:
        # the closed form of issue 2's mass–spring check would also hold here; the
        # arrays are the run's: the CSV rows are the same numbers
        assert len(z["t_computer"]) == len(csv) - 1
        assert z["xi"][1] == pytest.approx(float(csv[2].split(",")[2]), rel=1e-9)
    png = client.get(f"/api/runs/{jid}/plots/recorder.png")
    assert png.status_code == 200 and png.content[:4] == b"\x89PNG"
    assert client.get(f"/api/runs/{jid}/plots/nothing.png").status_code == 404
    html = client.get(f"/api/runs/{jid}/report.html")
    assert html.status_code == 200 and "Spring" in html.text
    # made in a render worker like the rest: the patch board with the run's values
    board = html.text[html.text.index('<svg id="board-fig-0"'):]
    board = board[:board.index("</svg>")]
    assert board.count('class="element ') == 3 and ">0.400<" in board


def test_a_run_report_from_the_api_has_the_fit_to_section_16(client: TestClient) -> None:
    """As `beac report`: the comparison table has the fitted column, whose frequency and
    stroke are section 16's 600 cycles/min and 17.5 in (issue 15, item 4)."""
    r = client.post("/api/runs", json={"patch": "pescara", "until_real": 6})
    assert r.status_code in (200, 201, 202), r.text
    jid = r.json()["id"]
    job = client.get(f"/api/runs/{jid}", params={"wait": 60}).json()
    assert job.get("status") == "done", job
    html = client.get(f"/api/runs/{jid}/report.html").text
    table = html[html.index("<h2>Beside section 16</h2>"):]
    table = table[:table.index("</table>")]
    head = re.findall(r"<th>(.*?)</th>", table)
    col = head.index("fitted to section 16")
    rows = {cells[0]: cells for cells in (re.findall(r"<td[^>]*>(.*?)</td>", row)
                                          for row in re.findall(r"<tr>(.*?)</tr>", table))
            if cells}
    assert float(rows["Frequency, cycles/min"][col]) == pytest.approx(600.0, rel=1e-3)
    assert float(rows["Stroke, in"][col]) == pytest.approx(17.5, rel=1e-3)


_FIG06 = (Path(__file__).parents[2] / "patches" / "fig06_mass_spring.toml").read_text()


@pytest.mark.parametrize("body, field, words", [
    # a duration past the server's cap names that cap, not the engine's own (1e6 s)
    ({"patch": "fig06_mass_spring", "until": 1e308}, "until",
     "is more than the 20000 s a run may take"),
    ({"patch": "fig06_mass_spring", "sample_dt": 1e-300}, "sample_dt",
     "2e+301 samples is more than the"),
    # a patch's own [run] options are checked before the run is queued, as the request's
    ({"patch_text": _FIG06.replace("[run]\n", "[run]\nrtol = 1e-300\n")}, "rtol",
     "rtol below 1e-14 is beyond double precision"),
    ({"patch_text": _FIG06.replace('{ from = "A3", pot = "P2", gain = 10 }',
                                   '{ from = "A3", pot = "P2", gain = 1e308 }')},
     "inputs[1].gain", "gain 1e+308 is more than 1e+06 in magnitude"),
])
def test_bad_runs_are_refused_with_what_to_fix_and_nothing_is_queued(
        client: TestClient, body: dict, field: str, words: str) -> None:
    store = client.app.state.jobs.store  # type: ignore[attr-defined]
    before = len(store.list(limit=10_000))
    r = client.post("/api/runs", json=body)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert any(field in ".".join(str(x) for x in d["loc"]) for d in detail), detail
    assert any(words in d["msg"] for d in detail), detail
    assert len(store.list(limit=10_000)) == before


@pytest.mark.parametrize("body, status, field", [
    ({"patch": "pescara", "grid": {"fuel_nrg": {"start": 1, "stop": 2, "count": 2}}}, 422,
     "grid.fuel_nrg"),
    ({"patch": "pescara", "grid": {"P_b0": {"start": 1, "stop": 2, "count": 2,
                                            "unit": "furlong"}}}, 422, "grid.P_b0"),
    ({"patch": "pescara", "grid": {"P_b0": {"start": 1, "stop": 2, "count": 2,
                                            "unit": "s"}}}, 422, "grid.P_b0"),
    ({"patch": "pescara", "grid": {}}, 422, "grid"),
    ({"patch": "pescara", "grid": {"P_b0": {"start": 250, "stop": 300, "count": 0}}}, 422,
     "grid.P_b0.count"),
    ({"patch": "pescara", "grid": {"fuel_energy": {"start": 1e4, "stop": 1e5,
                                                   "count": 100000},
                                   "P_b0": {"start": 250, "stop": 300, "count": 10000}}},
     422, "grid"),
    ({"patch": "pescara", "grid": {"P_b0": {"start": 1e308, "stop": -1e308, "count": 3}}},
     422, "grid.P_b0"),
    ({"patch_text": _FIG06.replace("[run]\n", "[run]\nrtol = 1e-300\n"), "grid": {
        "P1": {"start": 0.1, "stop": 0.2, "count": 2}}}, 422, "rtol"),
    ({"patch": "pescara", "points": []}, 422, "points"),
    ({"patch": "pescara", "points": [{"P14.1": 1.5}]}, 422, "points[0].P14.1"),
    ({"patch": "pescara", "grid": GRID, "until": 1e12}, 422, "until"),
    ({"patch": "../etc/passwd", "grid": GRID}, 422, "patch"),
    ({"patch": "parts/engine", "grid": GRID}, 422, "patch"),
    ({"patch_text": "[patch]\ntitle = 'x'\n[elements.A1]\ntype = 'nonsense'\n", "grid": GRID},
     422, "type"),
])
def test_bad_sweeps_are_refused_and_nothing_is_queued(client: TestClient, body: dict,
                                                      status: int, field: str) -> None:
    store = client.app.state.jobs.store  # type: ignore[attr-defined]
    before = len(store.list(limit=10_000))
    r = client.post("/api/sweeps", json=body)
    assert r.status_code == status, r.text
    locs = [".".join(str(x) for x in d["loc"]) for d in r.json()["detail"]]
    assert any(field in loc for loc in locs), locs
    assert len(store.list(limit=10_000)) == before


def test_beyond_loopback_the_job_endpoints_need_the_key(tmp_path: Path) -> None:
    cfg = ServerSettings(host="0.0.0.0", api_key="s3cret-key-for-tests", store_dir=tmp_path)
    with TestClient(create_app(cfg), base_url=LOCAL) as c:
        body = {"patch": "fig06_mass_spring", "until": 1}
        assert c.post("/api/runs", json=body).status_code == 401
        assert c.post("/api/runs", json=body,
                      headers={"X-API-Key": "wrong-key-wrong-key"}).status_code == 401
        ok = c.post("/api/runs", json=body, headers={"X-API-Key": "s3cret-key-for-tests"})
        assert ok.status_code == 202
        assert c.get("/api/patches").status_code == 200        # the console stays open
    off = ServerSettings(host="0.0.0.0", store_dir=tmp_path / "b")
    with TestClient(create_app(off), base_url=LOCAL) as c:
        r = c.post("/api/runs", json={"patch": "fig06_mass_spring"})
        assert r.status_code == 403 and "BEAC_API_KEY" in r.json()["detail"]


def test_a_killed_server_finishes_its_sweep_and_stores_no_point_twice(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = tmp_path / "store"
    env = {"BEAC_STORE_DIR": str(store), "BEAC_WORKERS": "2"}
    body = {"patch": "pescara", "until_real": 2.0,
            "grid": {"fuel_energy": {"start": 38000, "stop": 46000, "count": 40},
                     "P_b0": {"start": 280, "stop": 300, "count": 3}}}
    with running_server(env) as (base, proc):
        sid = httpx.post(f"http://{base}/api/sweeps", json=body, timeout=30).json()["id"]
        deadline = time.monotonic() + 120
        while True:
            job = httpx.get(f"http://{base}/api/sweeps/{sid}", timeout=30).json()
            if job["n_done"] >= 10:
                break
            assert time.monotonic() < deadline, "the sweep did not start"
            time.sleep(0.05)
        stop_group(proc, signal.SIGKILL)          # the server and its workers, mid-sweep
    assert job["status"] == "running" and job["n_done"] < 120
    with sqlite3.connect(store / "jobs.sqlite3") as db:
        before = dict(db.execute("SELECT idx, finished FROM points WHERE job_id = ? AND "
                                 "status = 'done'", (sid,)).fetchall())
    assert 10 <= len(before) < 120
    with running_server(env) as (base, _):
        done = httpx.get(f"http://{base}/api/sweeps/{sid}", params={"wait": 60},
                         timeout=90).json()
        deadline = time.monotonic() + 300
        while done["status"] != "done":
            assert time.monotonic() < deadline
            done = httpx.get(f"http://{base}/api/sweeps/{sid}", params={"wait": 30},
                             timeout=60).json()
    with sqlite3.connect(store / "jobs.sqlite3") as db:
        rows = db.execute("SELECT idx, status, finished FROM points WHERE job_id = ?",
                          (sid,)).fetchall()
    assert sorted(i for i, _, _ in rows) == list(range(120))        # none lost, none twice
    assert all(s == "done" for _, s, _ in rows)
    after = {i: f for i, _, f in rows}
    assert all(after[i] == f for i, f in before.items())     # kept, not computed again
    # and the points are right: two of them against beac run
    table = {r["idx"]: r for r in done["table"]}
    for idx in (0, 119):
        r = table[idx]
        assert main(["run", "pescara", "--set", f"fuel_energy={r['fuel_energy']!r} ft*lbf",
                     "--set", f"P_b0={r['P_b0']!r} psi", "--until-real", "2", "--json"]) in (0, 1)
        m = json.loads(capsys.readouterr().out)["metrics"]
        assert r["frequency_cpm"] == pytest.approx(m["frequency_cpm"], rel=1e-9)


def test_dask_local_cluster_gives_the_local_pools_table(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    from distributed import LocalCluster

    args = ["sweep", "pescara", "--grid", "fuel_energy=40000:46000:3",
            "--grid", "P_b0=280:300:2", "--until-real", str(UNTIL_REAL), "--json"]
    assert main([*args, "--workers", "2"]) == 0
    local = json.loads(capsys.readouterr().out)["table"]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0") as cluster:
        assert main([*args, "--dask", cluster.scheduler_address]) == 0
        dask = json.loads(capsys.readouterr().out)["table"]
    assert [r["state"] for r in dask] == [r["state"] for r in local]
    for a, b in zip(dask, local, strict=True):
        for k in KEYS:
            assert a[k] == pytest.approx(b[k], rel=1e-12)


def test_an_unreachable_dask_scheduler_is_a_clear_error(capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    rc = main(["sweep", "pescara", "--grid", "fuel_energy=40000:46000:3", "--until", "10",
               "--dask", "tcp://127.0.0.1:9"])
    assert rc == 2
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err


def _engine_missing() -> None:
    raise ModuleNotFoundError("No module named 'beac'")


def test_dask_workers_that_cannot_run_the_engine_are_a_clear_error(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """Workers are warmed when the executor connects: one that cannot load the engine (as
    a worker without this package) fails the sweep at once, with what to install."""
    from distributed import LocalCluster

    from beac.jobs import executor

    monkeypatch.setattr(executor, "warm", _engine_missing)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=":0") as cluster:
        rc = main(["sweep", "pescara", "--grid", "fuel_energy=40000:46000:3", "--until",
                   "10", "--dask", cluster.scheduler_address])
    err = capsys.readouterr().err
    assert rc == 2
    assert "cannot run the engine" in err and "No module named 'beac'" in err
    assert "install this package" in err


def test_delete_cancels_a_sweep_and_freezes_its_table(client: TestClient) -> None:
    body = {"patch": "pescara", "until_real": 2.0,
            "grid": {"fuel_energy": {"start": 30000, "stop": 50000, "count": 200}}}
    sid = client.post("/api/sweeps", json=body).json()["id"]
    r = client.delete(f"/api/sweeps/{sid}")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    a = client.get(f"/api/sweeps/{sid}").json()
    time.sleep(2.0)                     # batches in flight finish, and are dropped
    b = client.get(f"/api/sweeps/{sid}").json()
    assert a["status"] == b["status"] == "cancelled"
    assert a["n_done"] == b["n_done"] < 200                 # nothing more is queued
    assert client.delete("/api/sweeps/nope").status_code == 404


@pytest.mark.parametrize("path, detail", [
    ("/api/sweeps/doesnotexist", "no sweep 'doesnotexist'"),
    ("/api/runs/doesnotexist", "no run 'doesnotexist'"),
    ("/api/sweeps/doesnotexist/plots/map.png", "no sweep 'doesnotexist'"),
    ("/api/sweeps/" + "z" * 300, "no sweep '" + "z" * 40 + "...' (300 characters)"),
])
def test_an_unknown_job_is_named_once_quoted(client: TestClient, path: str,
                                             detail: str) -> None:
    r = client.get(path)
    assert r.status_code == 404 and r.json()["detail"] == detail


def _json_error(text: str) -> str:
    """What Python's own JSON parser says of ``text``: why and where it stopped."""
    try:
        json.loads(text)
    except json.JSONDecodeError as exc:
        return f"the body is not valid JSON ({exc.msg} at character {exc.pos})"
    raise AssertionError(f"{text!r} is JSON")


_NOT_JSON = '{"patch": "pescara", grid'


@pytest.mark.parametrize("send, loc, words", [
    # a body that is not JSON: where the parser stopped, and no echo of an empty object
    ({"content": _NOT_JSON.encode(), "headers": {"content-type": "application/json"}},
     ["body"], _json_error(_NOT_JSON)),
    # what Python's JSON parser refuses without a syntax error (RecursionError; the
    # ValueError of int() past 4,300 digits; UnicodeDecodeError): FastAPI's bare 400 before
    ({"content": b"[" * 5000 + b"]" * 5000, "headers": {"content-type": "application/json"}},
     ["body"], "the body could not be read as JSON (nested too deeply)"),
    ({"content": b'{"patch": "pescara", "until": ' + b"2" * 5000 + b"}",
      "headers": {"content-type": "application/json"}},
     ["body"], "the body could not be read as JSON (a number with too many digits)"),
    ({"content": b'{"patch": "pesc\xc3\x28ara"}', "headers": {"content-type": "application/json"}},
     ["body"], "the body could not be read as JSON (not UTF-8 text)"),
    # JSON sent as another type (curl's -d without -H): the header it needs
    ({"content": b'{"patch": "pescara"}', "headers": {"content-type":
                                                     "application/x-www-form-urlencoded"}},
     ["body"], "sent with the header Content-Type: application/json"),
    # the header is named as a header
    ({"json": {"patch": "pescara", "grid": GRID}, "headers": {"Idempotency-Key": "k" * 201}},
     ["header", "Idempotency-Key"], "at most 200 characters"),
])
def test_a_malformed_submission_says_where_and_queues_nothing(
        client: TestClient, send: dict, loc: list, words: str) -> None:
    store = client.app.state.jobs.store  # type: ignore[attr-defined]
    before = len(store.list(limit=10_000))
    r = client.post("/api/sweeps", **send)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert [d["loc"] for d in detail] == [loc] and words in detail[0]["msg"], detail
    assert "input" not in detail[0] or detail[0]["input"] != "{}"
    assert len(store.list(limit=10_000)) == before


@pytest.mark.parametrize("wait", ["NaN", "inf", "-inf"])
def test_a_wait_that_is_not_a_number_of_seconds_is_named_so(client: TestClient,
                                                           wait: str) -> None:
    for kind in ("sweeps", "runs"):
        r = client.get(f"/api/{kind}/whatever", params={"wait": wait})
        assert r.status_code == 422, r.text
        (d,) = r.json()["detail"]
        assert d["loc"] == ["query", "wait"] and d["msg"] == "Input should be a finite number"


def test_explicit_points_are_stored_once_as_rows(client: TestClient) -> None:
    """A sweep of explicit points keeps them as its table's rows, not again in its
    request (read at every poll and in every listing); a retry with the same points is
    still the same job."""
    pts = [{"fuel_energy": 40000.0 + 10.0 * i} for i in range(300)]
    body = {"patch": "pescara", "until_real": 0.05, "points": pts}
    r = client.post("/api/sweeps", json=body, headers={"Idempotency-Key": "explicit-300"})
    assert r.status_code == 202, r.text
    job = r.json()
    assert "points" not in job["request"] and job["n_points"] == 300
    again = client.post("/api/sweeps", json=body, headers={"Idempotency-Key": "explicit-300"})
    assert again.status_code == 200 and again.json()["id"] == job["id"]
    done = client.get(f"/api/sweeps/{job['id']}", params={"wait": 60}).json()
    assert done["status"] == "done"
    assert [row["fuel_energy"] for row in done["table"]] == [p["fuel_energy"] for p in pts]
    listed = next(j for j in client.get("/api/sweeps").json() if j["id"] == job["id"])
    assert "points" not in listed["request"]


def test_a_heavy_table_is_built_once_and_kept(client: TestClient,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """A finished sweep's table never changes: a heavy one (past HEAVY_TABLE_ROWS, here
    lowered to 2) is built once per view and sent from the cache after, byte for byte."""
    from beac.api.routes import sweeps
    r = client.post("/api/sweeps", json={"patch": "pescara", "until_real": 0.05, "grid": GRID})
    jid = r.json()["id"]
    assert client.get(f"/api/sweeps/{jid}", params={"wait": 60}).json()["status"] == "done"
    monkeypatch.setattr(sweeps, "HEAVY_TABLE_ROWS", 2)
    built = []
    body = sweeps.json_body
    monkeypatch.setattr(sweeps, "json_body", lambda *a: built.append(1) or body(*a))
    first = client.get(f"/api/sweeps/{jid}")
    second = client.get(f"/api/sweeps/{jid}")
    assert first.status_code == second.status_code == 200
    assert first.content == second.content and len(built) == 1
    along = client.get(f"/api/sweeps/{jid}", params={"along": "fuel_energy"})
    assert "steady_ranges" in along.json() and len(built) == 2
    assert len(first.json()["table"]) == 6
    # the CSV view too
    written = []
    to_csv = sweeps.tables.to_csv
    monkeypatch.setattr(sweeps.tables, "to_csv", lambda *a: written.append(1) or to_csv(*a))
    csvs = [client.get(f"/api/sweeps/{jid}/table.csv") for _ in range(3)]
    assert len(written) == 1 and csvs[0].content == csvs[1].content == csvs[2].content
    assert csvs[0].headers["content-type"] == "text/csv; charset=utf-8"
    lines = csvs[0].text.splitlines()
    assert len(lines) == 7 and lines[0].split(",")[:2] == list(first.json()["columns"][:2])


def test_a_running_heavy_table_is_built_again_at_most_so_often(
        client: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    """A running sweep's table changes with each batch: a poll within ``running_s`` of the
    last build gets that build (the progress it shows is its own), a later one a new
    build, and the finished table is built once more, as it ends."""
    from beac.api.routes import sweeps
    jobs = client.app.state.jobs  # type: ignore[attr-defined]
    monkeypatch.setattr(sweeps, "HEAVY_TABLE_ROWS", 2)
    monkeypatch.setattr(jobs.tables, "running_s", 3600.0)
    built = []
    body = sweeps.json_body
    monkeypatch.setattr(sweeps, "json_body", lambda *a: built.append(1) or body(*a))
    pts = [{"fuel_energy": 40000.0 + 100.0 * i} for i in range(60)]
    jid = client.post("/api/sweeps", json={"patch": "pescara", "until_real": 2,
                                           "points": pts}).json()["id"]
    deadline = time.monotonic() + 120
    while jobs.get(jid)["n_done"] == 0:
        assert time.monotonic() < deadline, "the sweep did not start"
        time.sleep(0.05)
    first = client.get(f"/api/sweeps/{jid}").json()
    assert first["status"] == "running", "the sweep ended before the test could poll it"
    n = len(built)
    while jobs.get(jid)["n_done"] == first["n_done"]:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    again = client.get(f"/api/sweeps/{jid}").json()
    assert again == first and len(built) == n          # the last build, as it was
    monkeypatch.setattr(jobs.tables, "running_s", 0.0)
    later = client.get(f"/api/sweeps/{jid}").json()
    assert len(built) == n + 1 and later["n_done"] > first["n_done"]
    assert sum(r["state"] is not None for r in later["table"]) >= later["n_done"]
    monkeypatch.setattr(jobs.tables, "running_s", 3600.0)
    done = client.get(f"/api/sweeps/{jid}", params={"wait": 60}).json()
    assert done["status"] == "done" and done["n_done"] == 60 and len(built) >= n + 2


def test_the_table_cache_keeps_the_most_recently_used_within_its_bytes() -> None:
    from beac.jobs.service import TableCache
    cache = TableCache(max_bytes=10)
    cache.put("a", b"1234")
    cache.put("b", b"5678")
    assert cache.get("a") == b"1234"             # now the most recently used
    cache.put("c", b"90ab")                       # 12 bytes: the least recent goes
    assert cache.get("b") is None and cache.get("a") == b"1234" and cache.get("c") == b"90ab"
    cache.put("d", b"x" * 50)                     # larger than the cache: kept alone
    assert cache.get("d") == b"x" * 50 and cache.get("a") is None
