"""Bounded job work: the wall-clock limit per point, cancel stopping a running point,
ownership of jobs, and validation that does not grow with a sweep's size.

The references are outside the code under test: ``beac run --json`` (the CLI, one
piece of computer time), the engine's ``Machine.run_until`` in one call, and what
the store's SQLite file holds.
"""

from __future__ import annotations

import asyncio
import json
import sqlite3
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from beac.analysis.runs import RunResult
from beac.cli import main
from beac.engine.machine import Machine, options_for
from beac.jobs import points as P
from beac.jobs.service import IdempotencyConflict, JobService
from beac.jobs.spec import Limits, RunJobRequest, SweepRequest, points_to_check
from beac.jobs.store import FINAL, JobStore

KEYS = ("frequency_cpm", "stroke_in", "engine_clearance_in", "bounce_clearance_in",
        "compressor_clearance_in")


def wait_final(svc: JobService, jid: str, timeout: float) -> dict:
    end = time.monotonic() + timeout
    while True:
        job = svc.get(jid)
        assert job is not None
        if job["status"] in FINAL or time.monotonic() > end:
            return job
        time.sleep(0.05)


@pytest.fixture()
def one_worker(tmp_path: Path) -> Iterator[JobService]:
    svc = JobService(tmp_path / "store", Limits(100, 1e6, 10**9, max_point_wall_s=2.0),
                     workers=1)
    assert svc.runner.executor.ready()   # the worker is started (and warm) before the clock runs
    yield svc
    svc.close()


def test_a_sliced_point_gives_the_metrics_of_beac_run_bit_for_bit(
        capsys: pytest.CaptureFixture[str]) -> None:
    patch, net = P.compiled("pescara", None)
    until = 3.0 * Machine(patch, network=net).alpha_t
    boundaries = []
    res = P.run_point(patch, net, {"fuel_energy": "44000 ft*lbf"}, until, wall_s=None,
                      cancelled=lambda: boundaries.append(1) is not None, slice_wall_s=1e-4)
    assert len(boundaries) > 20                     # it was cut into many slices
    assert main(["run", "pescara", "--set", "fuel_energy=44000 ft*lbf", "--until",
                 repr(until), "--json"]) in (0, 1)
    cli = json.loads(capsys.readouterr().out)["metrics"]
    fp = res["metrics"]
    assert fp["state"] == cli["state"]
    for k in KEYS:
        assert fp[k] == cli[k], k                   # equal, not merely close


def _sliced_and_whole(patch_id: str, until: float) -> tuple[Any, Any, Any, Any]:
    patch, net = P.compiled(patch_id, None)
    one = Machine(patch, None, options_for(patch), network=net)
    whole = one.run_until(until)
    m, sliced = P.advance_bounded(Machine(patch, None, options_for(patch), network=net),
                                  until, slice_wall_s=1e-5)
    return one, whole, m, sliced


@pytest.mark.parametrize("patch_id, until", [("fig25_relay_driver", 5.0),
                                             ("fig16_diesel", 5.0), ("pescara", 60.0)])
def test_a_sliced_run_takes_the_steps_and_events_of_one_call(patch_id: str, until: float
                                                             ) -> None:
    _, whole, _, sliced = _sliced_and_whole(patch_id, until)
    assert len(sliced.events) > 3
    assert [(e.t, e.kind, e.element) for e in sliced.events] == \
        [(e.t, e.kind, e.element) for e in whole.events]
    assert sliced.state.tolist() == whole.state.tolist()


def test_a_sliced_run_keeps_every_sample_of_one_call() -> None:
    _, whole, _, sliced = _sliced_and_whole("fig25_relay_driver", 5.0)
    assert sliced.times.tolist() == whole.times.tolist()
    assert sliced.values.tolist() == whole.values.tolist()


@pytest.mark.parametrize("patch_id", ["fig16_diesel", "fig18_compressor", "fig12_polytropic"])
def test_a_sliced_point_equals_one_call(patch_id: str) -> None:
    patch, net = P.compiled(patch_id, None)
    m = Machine(patch, None, options_for(patch), network=net)
    until = 5.0
    ref = RunResult(m, m.run_until(until), until)
    res = P.run_point(patch, net, {}, until, arrays=True)
    assert res["arrays"]["t_computer"].tolist() == ref.times.tolist()
    for name in m.channels:
        assert res["arrays"][name].tolist() == ref.channel(name).tolist(), name
    assert res["metrics"] == ref.metrics()


def test_slices_do_not_lift_the_engines_sample_cap() -> None:
    from beac.engine.errors import SettingError

    patch, net = P.compiled("fig06_mass_spring", None)
    with pytest.raises(SettingError, match="raise sample_dt"):
        P.run_point(patch, net, {}, 1e5, sample_dt=0.005, arrays=True)


# ~9 s (100,000 s of an undamped spring at rtol 1e-14) and ~95 s (1,000,000 s) of wall time
SLOW = {"patch": "fig06_mass_spring", "settings": {"v": "0 lbf*s/ft"}, "sample_dt": 100.0,
        "rtol": 1e-14}


def test_a_point_past_its_wall_limit_is_stored_as_failed_with_what_to_change(
        one_worker: JobService) -> None:
    job, _ = one_worker.submit(RunJobRequest(**SLOW, until=1e5))     # ~9 s; the limit 2 s
    done = wait_final(one_worker, job["id"], 120)
    assert done["status"] == "failed"
    assert "more than 2 s of wall time" in done["error"]
    assert "shorten 'until' or loosen rtol" in done["error"]
    assert one_worker.store.points(job["id"])[0]["status"] == "failed"


def _cancel_frees_the_worker(svc: JobService) -> None:
    # ~95 s of wall time on one worker, without a wall limit
    svc.runner.point_wall_s = None
    long, _ = svc.submit(RunJobRequest(**SLOW, until=1e6))
    end = time.monotonic() + 60
    while (svc.get(long["id"]) or {}).get("status") != "running":
        assert time.monotonic() < end
        time.sleep(0.05)
    time.sleep(2.0)                                  # the point is in the worker now
    assert svc.cancel(long["id"])["status"] == "cancelled"
    short, _ = svc.submit(RunJobRequest(patch="fig06_mass_spring", until=2))
    t0 = time.monotonic()
    done = wait_final(svc, short["id"], 30)
    assert done["status"] == "done", f"the follow-up was {done['status']} after " \
                                     f"{time.monotonic() - t0:.0f} s"
    time.sleep(1.0)
    after = svc.get(long["id"])
    assert after["status"] == "cancelled" and after["n_done"] == after["n_failed"] == 0
    assert svc.store.points(long["id"])[0]["status"] == "pending"     # nothing stored


def test_cancel_stops_a_running_point_and_frees_its_worker(one_worker: JobService) -> None:
    _cancel_frees_the_worker(one_worker)


def test_cancel_stops_a_running_point_on_dask(tmp_path: Path) -> None:
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0") as cluster:
        svc = JobService(tmp_path / "store", Limits(100, 1e6, 10**9),
                         dask=cluster.scheduler_address)
        try:
            _ = svc.runner.executor
            _cancel_frees_the_worker(svc)
        finally:
            svc.close()


def test_each_owner_sees_and_cancels_only_its_own_jobs(tmp_path: Path) -> None:
    svc = JobService(tmp_path / "store", Limits(100, 1e6, 10**9), workers=1)
    try:
        body = RunJobRequest(patch="fig06_mass_spring", until=2)
        a, created_a = svc.submit(body, key="k-1", owner="alice")
        b, created_b = svc.submit(body, key="k-1", owner="bob")        # the same key
        assert created_a and created_b and a["id"] != b["id"]
        again, created = svc.submit(body, key="k-1", owner="alice")
        assert not created and again["id"] == a["id"]
        with pytest.raises(IdempotencyConflict):
            svc.submit(RunJobRequest(patch="fig06_mass_spring", until=3), key="k-1",
                       owner="alice")
        assert svc.get(a["id"], "bob") is None and svc.get(a["id"], "alice") is not None
        assert svc.points(a["id"], "bob") is None
        assert len(svc.points(a["id"], "alice") or []) == 1
        assert [j["id"] for j in svc.list(owner="alice")] == [a["id"]]
        assert {j["id"] for j in svc.list()} == {a["id"], b["id"]}    # the administrator
        assert svc.cancel(a["id"], "bob") is None
        assert svc.get(a["id"])["status"] != "cancelled"
        assert svc.cancel(b["id"], None) is not None                  # admin cancels any
        assert svc.get(b["id"])["status"] == "cancelled"
        assert svc.get(a["id"], "alice", kind="sweep") is None
    finally:
        svc.close()


OLD_SCHEMA = """
CREATE TABLE jobs (id TEXT PRIMARY KEY, kind TEXT NOT NULL, status TEXT NOT NULL,
    created REAL NOT NULL, updated REAL NOT NULL, request TEXT NOT NULL,
    request_hash TEXT NOT NULL, idempotency_key TEXT UNIQUE, n_points INTEGER NOT NULL,
    error TEXT);
CREATE TABLE points (job_id TEXT NOT NULL REFERENCES jobs(id) ON DELETE CASCADE,
    idx INTEGER NOT NULL, params TEXT NOT NULL, status TEXT NOT NULL, result TEXT,
    finished REAL, PRIMARY KEY (job_id, idx));
"""


def test_an_older_store_gets_the_owner_column_and_keeps_its_keys(tmp_path: Path) -> None:
    with sqlite3.connect(tmp_path / "jobs.sqlite3") as db:
        db.executescript(OLD_SCHEMA)
        db.execute("INSERT INTO jobs VALUES ('j1', 'run', 'done', 1, 1, '{}', 'h', 'old-k', "
                   "1, NULL)")
        db.execute("INSERT INTO points VALUES ('j1', 0, '{}', 'done', '{}', 1)")
    store = JobStore(tmp_path)
    try:
        assert store.get("j1")["owner"] is None
        assert store.get("j1", "alice") is None             # no one's: the admin's only
        assert store.has_key("old-k") and not store.has_key("old-k", "alice")
        job, created = store.create("run", {}, "h", [{}], "old-k")
        assert not created and job["id"] == "j1" and job["idempotency_key"] == "old-k"
        _, created = store.create("run", {}, "h", [{}], "old-k", owner="alice")
        assert created
    finally:
        store.close()
    with sqlite3.connect(tmp_path / "jobs.sqlite3") as db:
        cols = [r[1] for r in db.execute("PRAGMA table_info(jobs)")]
    assert "owner" in cols


def test_a_sweep_of_many_explicit_points_is_validated_without_building_each(
        tmp_path: Path) -> None:
    pts = [{"fuel_energy": f"{40000 + i * 0.25!r} ft*lbf", "P_b0": 280 + i * 1e-3}
           for i in range(20_000)]
    chosen = points_to_check(pts)
    # the extremes of every name and spelling, the first and the last: a handful
    assert set(chosen) == {0, 19_999} and len(chosen) <= 64
    pts[12_345]["P_b0"] = "3 furlong"                       # a new spelling is checked
    assert 12_345 in points_to_check(pts)
    svc = JobService(tmp_path / "store", Limits(20_000, 1e6, 10**9), workers=1)
    try:
        with pytest.raises(Exception) as err:
            svc.submit(SweepRequest(patch="pescara", points=pts, until_real=1.0))
        assert getattr(err.value, "field", "").startswith("points[12345]")
        assert svc.list() == []
    finally:
        svc.close()


def test_reports_and_figures_are_made_outside_the_server_process(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from beac.analysis import runs
    from beac.engine.errors import BeacError
    from beac.jobs.renders import FigureNotFound

    def not_here(*a: object, **k: object) -> None:
        raise AssertionError("a run was computed in the server process")
    monkeypatch.setattr(runs, "run_patch", not_here)
    svc = JobService(tmp_path / "store", Limits(100, 1e6, 10**9), workers=1,
                     max_render_points=1000)
    try:
        job, _ = svc.submit(RunJobRequest(patch="fig06_mass_spring", until=4))
        assert wait_final(svc, job["id"], 120)["status"] == "done"

        async def go() -> None:
            rep = await svc.run_report(job["id"], "html")
            assert rep.media_type.startswith("text/html") and b"Spring" in rep.data
            assert (await svc.run_report(job["id"], "html")).data == rep.data
            png = await svc.run_plot(job["id"], "recorder", "png")
            assert png.data[:4] == b"\x89PNG" and png.filename.endswith("-recorder.png")
            with pytest.raises(FigureNotFound, match="use one of .*recorder"):
                await svc.run_plot(job["id"], "nothing", "png")
            body = {"kind": "recorder", "t": [0.0] * 600,
                    "channels": [{"name": "x", "volts": [0.0] * 600}]}
            with pytest.raises(BeacError, match="1200 numbers"):      # t counts too
                await svc.render_figure(body, "png")
            bad = {"kind": "xy", "x": {"name": "x", "volts": [0.0, 1.0]},
                   "y": {"name": "y", "volts": [1.0, 2.0], "per_volt": 0.0}}
            with pytest.raises(BeacError, match="per_volt"):
                await svc.render_figure(bad, "svg")
        asyncio.run(go())
    finally:
        svc.close()


def test_a_render_past_its_timeout_is_stopped_and_the_next_one_works(tmp_path: Path) -> None:
    from beac.jobs.renders import RenderTimeout

    svc = JobService(tmp_path / "store", Limits(100, 1e6, 10**9), workers=1,
                     render_timeout_s=3.0)
    try:
        # the report computes the run again (~9 s): more than the 3 s allowed
        long, _ = svc.submit(RunJobRequest(**SLOW, until=1e5))
        short, _ = svc.submit(RunJobRequest(patch="fig06_mass_spring", until=2))
        assert wait_final(svc, long["id"], 120)["status"] == "done"
        assert wait_final(svc, short["id"], 60)["status"] == "done"

        async def go() -> None:
            with pytest.raises(RenderTimeout, match="more than 3 s"):
                await svc.run_report(long["id"], "html")
            svc.renders.timeout_s = 60.0
            rep = await svc.run_report(short["id"], "html")
            assert b"Spring" in rep.data
        asyncio.run(go())
    finally:
        svc.close()


def test_the_wall_limit_counts_from_when_the_point_began() -> None:
    """A point of several runs (an autoscaled one) has one wall-clock limit in all: a run
    that starts after the point's limit has passed stops at its first slice."""
    patch, net = P.compiled("fig06_mass_spring", None)
    m = Machine(patch, options=options_for(patch), network=net)
    with pytest.raises(P.PointTimeout, match="more than 10 s of wall time"):
        P.advance_bounded(m, 100.0, wall_s=10.0, started=time.perf_counter() - 11.0)
    assert m.t < 100.0 * P.PROBE * 1.001            # one probe slice, then the check


def test_an_autoscaled_point_measures_and_reruns_under_its_limits() -> None:
    """pescara at 46,000 ft·lb overloads (issue 15): every run of its rescaling, the
    unclipped measurements and the rerun, is taken through the sweep's bounded advance, so
    a cancel or the wall limit stops them; and a stopped measurement is not mistaken for a
    machine that runs away."""
    from beac.analysis import autoscale

    patch, net = P.compiled("pescara", None)
    a = {"fuel_energy": "46000 ft*lbf"}
    until = 1200.0                                   # 12 s of the real machine
    first = P.run_point(patch, net, a, until)
    assert first["state"] == "overloaded"
    autoscale._LAST.pop(id(net), None)
    seen: list[bool] = []

    def counting(m: Machine, t: float):  # noqa: ANN202
        seen.append(bool(m.settings.unclipped))
        return P.advance_bounded(m, t)
    again = autoscale.rescale_point(patch, net, a, until, first,
                                    lambda s: P.run_point(patch, net, s, until),
                                    advance=counting)
    assert again["state"] == "steady" and "alpha_PE" in again["scaling"]
    assert seen and all(seen)                        # the measurements: unclipped runs
    autoscale._LAST.pop(id(net), None)

    def stopped(m: Machine, t: float):  # noqa: ANN202
        raise P.PointCancelled
    with pytest.raises(P.PointCancelled):
        autoscale.rescale_point(patch, net, a, until, first,
                                lambda s: P.run_point(patch, net, s, until), advance=stopped)

    def late(m: Machine, t: float):  # noqa: ANN202
        return P.advance_bounded(m, t, wall_s=1.0, started=time.perf_counter() - 2.0)
    with pytest.raises(P.PointTimeout):
        autoscale.rescale_point(patch, net, a, until, first,
                                lambda s: P.run_point(patch, net, s, until), advance=late)


def test_a_batch_sizes_a_point_s_first_slice_from_the_last_point_and_gets_its_numbers() -> None:
    """In a batch, a point's first slice is sized from the wall time per computer second of
    the point before (``rate``): a sweep's points then run in one call each, and their
    results are those of the same points run alone (probed, in slices)."""
    patch, net = P.compiled("pescara", None)
    until = 1.5 * Machine(patch, network=net).alpha_t
    opts = options_for(patch)
    opts.sample_dt = until / 100
    checks = []
    m, _ = P.advance_bounded(Machine(patch, None, opts, network=net), until,
                             cancelled=lambda: checks.append(1) is not None)
    assert checks                                    # probed: more than one slice
    checks.clear()
    m, _ = P.advance_bounded(Machine(patch, None, opts, network=net), until,
                             cancelled=lambda: checks.append(1) is not None, rate=1e-6)
    assert not checks                                # one slice
    points = [(i, {"fuel_energy": 38000.0 + 2000.0 * i, "P_b0": 280.0 + 5.0 * i})
              for i in range(4)]
    batch = P.run_batch({"patch": "pescara", "until": until, "points": points})
    for (idx, status, res), (_, a) in zip(batch, points, strict=True):
        alone = P.run_point(patch, net, a, until)
        assert status == "done"
        assert res["steps"] == alone["steps"], idx
        for k in KEYS:
            assert res["metrics"][k] == alone["metrics"][k], (idx, k)


def test_the_first_slice_at_a_known_rate_aims_at_half_a_slice_of_wall_time() -> None:
    """``_sliced``: probed, the first slice is 1/64 of the run; at a known rate it is sized
    to cost FIRST_SLICE (half) of ``slice_wall_s``, and each next slice grows at most 8x.
    (A lane group of eight pescara points of 3.2 s real costs about 20 ms: in one call.)"""
    def slices(rate: float | None) -> list[float]:
        ts: list[float] = []
        P._sliced(lambda t: ts.append(t) is None, 0.0, 400.0, wall_s=None, cancelled=None,
                  slice_wall_s=0.1, t_start=0.0, rate=rate)
        return ts
    assert P.FIRST_SLICE == 0.5
    assert slices(None)[:2] == [6.25, 56.25]                # 400/64, then 8x that more
    assert slices(1e-3) == [50.0, 400.0]                    # 0.1 * 0.5 / 1e-3, then the rest
    assert slices(1e-6) == [400.0]                          # cheap: the whole run at once
    assert slices(1.0)[0] == 6.25                           # dear: never less than the probe


def test_a_batch_past_its_budget_hands_back_the_points_it_has_not_begun() -> None:
    """``budget_s`` is checked between points: past it, the batch returns the points it
    finished (at least one), each with the numbers it has when run in a whole batch."""
    points = [(i, {"fuel_energy": 40000.0 + 1000.0 * i}) for i in range(4)]
    task = {"patch": "pescara", "until": 100.0, "points": points}
    whole = P.run_batch(task)
    first = P.run_batch({**task, "budget_s": 0.0})
    assert [i for i, _, _ in whole] == [0, 1, 2, 3]
    assert [i for i, _, _ in first] == [0]
    assert first[0][2]["metrics"] == whole[0][2]["metrics"]
    assert len(P.run_batch({**task, "budget_s": 60.0})) == 4


class _AskedOnceBegun:
    """A hand-back count that has changed by the time a batch looks at it a second time
    (its first look is as it begins)."""

    def __init__(self) -> None:
        self.looks = 0

    @property
    def value(self) -> int:
        self.looks += 1
        return 0 if self.looks == 1 else 1


def test_a_batch_asked_to_hand_back_returns_the_groups_it_has_begun(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Asked (``hand_back_count`` changed), a batch stops after its lane group under way
    if the points it has not begun would take at least its ``hand_back_s``, and returns
    the points it finished, each with the numbers it has in a whole batch; points that
    would take less, or a task with no ``hand_back_s``, run to the end."""
    points = [(i, {"fuel_energy": 40000.0 + 500.0 * i}) for i in range(12)]
    task = {"patch": "pescara", "until": 100.0, "points": points}
    whole = P.run_batch(task)
    monkeypatch.setattr(P, "_hand_backs", _AskedOnceBegun())
    first = P.run_batch({**task, "hand_back_s": 0.0})
    k = len(first)
    assert 0 < k < len(points) and k == P.lanes_for(P.compiled("pescara", None)[1], 100.0,
                                                     100.0)
    assert [i for i, _, _ in first] == list(range(k))
    assert [r["metrics"] for _, _, r in first] == [r["metrics"] for _, _, r in whole[:k]]
    monkeypatch.setattr(P, "_hand_backs", _AskedOnceBegun())
    assert len(P.run_batch({**task, "hand_back_s": 3600.0})) == len(points)
    monkeypatch.setattr(P, "_hand_backs", _AskedOnceBegun())
    assert len(P.run_batch(task)) == len(points)
