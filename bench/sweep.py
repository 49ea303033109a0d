"""Sweep throughput: a fuel_energy × P_b0 sweep of pescara, 30 real-machine cycles a point.

Measured in one run, on the same points:

(a) the project's sweep (job store + local process pool, one worker per core), on a
    fresh service whose workers have all started (``LocalExecutor.ready``: each has run
    its initializer; without the wait, a sweep could begin while one worker was still
    loading, and be timed on one core for its first 0.4 s), and again on a service
    whose workers have run a short sweep of the
    patch (``warm_*``: a server's second sweep of a patch does not compile the patch or
    load its kernel again in each worker),
(b) a loop of single engine runs in this process (``run_patch`` per point),
(c) the solve_ivp baseline of bench/engine.py (the digital reference at the
    loosest tolerance that keeps frequency and stroke within 1e-4), per point,
(d) bench/handwritten.py's solver of the same model, per point, in this process (one
    core: ``handwritten_loop_vs_baseline``; ``lanes_over_handwritten``, the rate of a
    task's points run in lanes in this process, below, against it),
and Dask LocalCluster with one and with two worker processes (configured as compose.yaml
configures its Dask services); and the project's
sweep again with ``autoscale`` (``autoscale_overhead``: its time over the plain one's).

(b), (c) and (d) run on a sample of the points (the first two are slow); rates are points
per wall second; each figure is the best of two sweeps or loops (of six on Dask), but
the plain sweep and the loops (b), (c) and (d), whose rates the speedups divide, are the
best of three rounds of one of each (the load of a shared machine falls on them alike).
Usage: ``python bench/sweep.py [--points 400]``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from contextlib import ExitStack

sys.path.insert(0, os.path.dirname(__file__))
import handwritten  # noqa: E402
from _common import result  # noqa: E402
from beac.analysis.reference import FreePistonData, run_reference  # noqa: E402
from beac.analysis.runs import run_patch  # noqa: E402
from beac.engine.machine import Machine  # noqa: E402
from beac.jobs.service import JobService  # noqa: E402
from beac.jobs.spec import GridAxis, Limits, SweepRequest  # noqa: E402

UNTIL_REAL = 3.2          # ≈ 30 cycles at the machine's 500–600 cycles per minute
REPEAT = 2                # sweeps timed per configuration; the best counts
ROUNDS = 3                # rounds of a plain sweep, a loop of (b) and a loop of (c)
DASK_REPEAT = 6           # the same on each Dask cluster (interleaved), whose rates (and so
                          # their ratio) swing most on a loaded machine
WARM_POINTS_PER_WORKER = 4  # the short sweep a warm service has run (quadrupled: a grid)
LANE_POINTS = 64          # points of the task timed in lanes and one at a time


def request(n: int, rtol: float | None, autoscale: bool = False) -> SweepRequest:
    side = max(2, round(math.sqrt(n)))
    return SweepRequest(patch="pescara", until_real=UNTIL_REAL, rtol=rtol,
                        autoscale=True if autoscale else None, grid={
        "fuel_energy": GridAxis(start=36000, stop=48000, count=side),
        "P_b0": GridAxis(start=270, stop=310, count=max(1, n // side))})


def timed_sweep(n: int, rtol: float | None, *, workers: int | None = None,
                dask: str | None = None, autoscale: bool = False, warm: bool = False
                ) -> tuple[float, int, list[dict]]:
    """One sweep of ``n`` points on a fresh service; with ``warm``, on a service that has
    run a short sweep of the patch first (as a server's workers have for every sweep of a
    patch after its first: the patch compiled and its kernel loaded in each of them)."""
    with tempfile.TemporaryDirectory() as d:
        svc = JobService(d, Limits(10**6, 1e6, 10**9), workers=workers, dask=dask)
        try:
            ex = svc.runner.executor                      # workers up and warm first
            if hasattr(ex, "ready") and not ex.ready():
                raise RuntimeError("the pool's workers did not start")
            if warm:
                job, _ = svc.submit(request(4 * WARM_POINTS_PER_WORKER * ex.workers, rtol))
                svc.runner.wait(job["id"], 600.0)
            job, _ = svc.submit(request(n, rtol, autoscale))
            t0 = time.perf_counter()
            svc.runner.wait(job["id"], 3600.0)        # woken by each finished batch
            dt = time.perf_counter() - t0
            pts = svc.store.points(job["id"])
        finally:
            svc.close()
    return dt, len(pts), pts


def compose_dask_env() -> dict[str, str]:
    """The Dask settings compose.yaml gives its scheduler and workers (``x-dask-env``)."""
    import yaml

    path = os.path.join(os.path.dirname(__file__), os.pardir, "compose.yaml")
    with open(path, encoding="utf-8") as f:
        return {k: str(v) for k, v in yaml.safe_load(f)["x-dask-env"].items()}


def dask_clusters(stack: ExitStack, rtol: float | None) -> dict[int, str]:
    """Dask LocalClusters of one and of two worker processes, up at once in ``stack``
    and each warmed by a short sweep: their schedulers' addresses, by workers.  They are
    configured as compose.yaml configures its Dask services (its x-dask-env: no worker
    profiler, slower health checks; their worker processes inherit the environment)."""
    import dask
    from distributed import LocalCluster

    os.environ.update(compose_dask_env())
    dask.config.refresh()
    clusters = {nw: stack.enter_context(LocalCluster(
        n_workers=nw, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=None)).scheduler_address for nw in (1, 2)}
    for address in clusters.values():
        timed_sweep(8, rtol, dask=address)                      # warm the workers
    return clusters


TOLS = (1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)


def loosest(metrics_at, ref: dict) -> float:
    """The loosest tolerance whose frequency and stroke are within 1e-4 of ``ref``."""
    for r in TOLS:
        m = metrics_at(r)
        if m["frequency_cpm"] is None or m["stroke_in"] is None:
            continue
        if max(abs(m["frequency_cpm"] / ref["frequency_cpm"] - 1),
               abs(m["stroke_in"] / ref["stroke_in"] - 1)) < 1e-4:
            return r
    return TOLS[-1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=400)
    ap.add_argument("--sample", type=int, default=12, help="points timed for (b) and (c)")
    ap.add_argument("--autoscale-only", action="store_true",
                    help="time only the plain and the autoscaled sweep")
    args = ap.parse_args()

    # each method at the loosest tolerance that keeps frequency and stroke within 1e-4 of
    # the converged digital reference (as bench/engine.py), on the patch's own settings
    m0 = Machine("pescara", mode="RESET")
    d0 = FreePistonData.from_namespace(m0.net.namespace(m0.settings))
    ref = run_reference(d0, UNTIL_REAL, rtol=1e-12).metrics(d0)
    e_rtol = loosest(lambda r: run_patch("pescara", until_real=UNTIL_REAL, rtol=r).metrics(),
                     ref)
    b_rtol = loosest(lambda r: run_reference(d0, UNTIL_REAL, rtol=r).metrics(d0), ref)
    h_rtol = loosest(lambda r: handwritten.solve(d0, UNTIL_REAL, r)[0], ref)
    print(f"tolerances: engine {e_rtol:g}, solve_ivp {b_rtol:g}, by hand {h_rtol:g}",
          flush=True)

    # (a): the best of REPEAT sweeps (this machine is shared and noisy); without
    # --autoscale-only, ROUNDS of them, each followed by one loop of (b) and one of (c)
    # over a sample of its points, so that a change in the machine's load falls on the
    # rates the speedups divide alike (sweeps first and loops later, the same code's
    # speedup_vs_baseline read 135 in one run and 268 in another)
    runs = [timed_sweep(args.points, e_rtol)]
    pts = runs[0][2]
    sample = pts[:: max(1, len(pts) // args.sample)][: args.sample]
    datas = []
    for p in sample:
        m = Machine("pescara", mode="RESET")
        m.assign(p["params"])
        datas.append(FreePistonData.from_namespace(m.net.namespace(m.settings)))

    def loop_seconds(run_one, items) -> float:
        t0 = time.perf_counter()
        for item in items:
            run_one(item)
        return time.perf_counter() - t0

    loops_b: list[float] = []
    loops_c: list[float] = []
    loops_d: list[float] = []
    for r in range(REPEAT if args.autoscale_only else ROUNDS):
        if r:
            runs.append(timed_sweep(args.points, e_rtol))
        if args.autoscale_only:
            continue
        loops_b.append(loop_seconds(lambda p: run_patch(
            "pescara", p["params"], until_real=UNTIL_REAL, rtol=e_rtol), sample))
        loops_c.append(loop_seconds(lambda d: run_reference(d, UNTIL_REAL, rtol=b_rtol),
                                    datas))
        loops_d.append(loop_seconds(lambda d: handwritten.solve(d, UNTIL_REAL, h_rtol),
                                    datas))
    t_a, n_a, pts = min(runs, key=lambda r: r[0] / r[1])
    rate_a = n_a / t_a
    print(f"(a) {n_a} points in {t_a:.2f} s (best of {len(runs)}; each: "
          f"{', '.join(f'{r[0]:.2f}' for r in runs)} s)", flush=True)
    # the same points run as a worker runs a task: in lane groups of points.LANES, and one
    # at a time (LANES = 1), in this process, on the kernel the sweep ran on; the two
    # interleaved, and before the warm and autoscaled sweeps (timed just after those, in
    # four runs, the lanes read 0.46-0.86 of the one-at-a-time rate, 1.10-1.12 here; no
    # compile was left running then, and what else was is not known)
    from beac.jobs import points as P
    lane_rates: dict[int, float] = {}
    if not args.autoscale_only:
        lane_task = {"patch": "pescara", "until": float(m0.alpha_t * UNTIL_REAL),
                     "rtol": e_rtol,
                     "points": [(i, p["params"]) for i, p in enumerate(pts[:LANE_POINTS])]}
        for _ in range(REPEAT):
            for lanes in (P.LANES, 1):
                saved, P.LANES = P.LANES, lanes
                try:
                    rate = len(lane_task["points"]) / loop_seconds(P.run_batch, [lane_task])
                finally:
                    P.LANES = saved
                lane_rates[lanes] = max(lane_rates.get(lanes, 0.0), rate)
        print(f"a task of {len(lane_task['points'])} points in this process: "
              f"{lane_rates[P.LANES]:.1f} points/s in lanes of {P.LANES}, "
              f"{lane_rates[1]:.1f} one at a time", flush=True)
    t_w, n_w, _ = min((timed_sweep(args.points, e_rtol, warm=True) for _ in range(REPEAT)),
                      key=lambda r: r[0] / r[1])
    print(f"(a, warm) {n_w} points in {t_w:.2f} s on workers that have run the patch",
          flush=True)
    # the same points with --autoscale: each one that overloads is rescaled and run again
    t_s, n_s, pts_s = min((timed_sweep(args.points, e_rtol, autoscale=True)
                           for _ in range(REPEAT)), key=lambda r: r[0] / r[1])
    rescaled = sum(1 for p in pts_s if (p["result"] or {}).get("scaling", "as patched")
                   != "as patched")
    overhead = (t_s / n_s) / (t_a / n_a)
    print(f"autoscaled: {n_s} points in {t_s:.2f} s, {rescaled} rescaled; "
          f"overhead {overhead:.2f}", flush=True)
    if args.autoscale_only:
        result(points_per_s=round(rate_a, 2), autoscaled_points_per_s=round(n_s / t_s, 2),
               rescaled_points=rescaled, autoscale_overhead=round(overhead, 2), points=n_a)
        return
    states: dict[str, int] = {}
    for p in pts:
        s = (p["result"] or {}).get("state", "?")
        states[s] = states.get(s, 0) + 1
    rate_b = len(sample) / min(loops_b)
    rate_c = len(datas) / min(loops_c)
    rate_d = len(datas) / min(loops_d)
    per_round = [(n / t) / (len(datas) / c) for (t, n, _), c in zip(runs, loops_c, strict=True)]
    print(f"speedup_vs_baseline in each round: {', '.join(f'{x:.0f}' for x in per_round)}",
          flush=True)

    # both clusters up at once and their sweeps interleaved, so that a change in the
    # machine's load falls on both rates alike rather than on their ratio (timed one
    # cluster after the other, the ratio swung from 1.46 to 1.87 between runs).  On a
    # machine of two cores the ratio stays below 2 for a reason of its own: the client,
    # the scheduler and the job service run in this process, and the one-worker sweep
    # has a core to spare for them, where the two-worker one gives them its workers' time
    # (0.10-0.15 s of CPU a sweep of about 0.6 s, measured per thread: the scheduler's
    # and client's event loop 40-50 ms of it).  The cores are not slower for being both
    # busy: a task's thread spends the same CPU a point with two workers as with one
    # (1.85 and 1.90 ms), and two processes running tasks side by side did 1.98-2.14
    # times the points of one.  bench/sweep_tasks.py splits the two workers' time into
    # busy, tail, gaps and the CPU they were given
    n_d = args.points
    with ExitStack() as stack:
        clusters = dask_clusters(stack, e_rtol)
        dask_runs: dict[int, list[float]] = {1: [], 2: []}
        for _ in range(DASK_REPEAT):
            for nw, address in clusters.items():
                t_d, n, _ = timed_sweep(n_d, e_rtol, dask=address)
                dask_runs[nw].append(n / t_d)
    dask_rates = {nw: max(r) for nw, r in dask_runs.items()}

    print(f"pescara sweep, {n_a} points of {UNTIL_REAL} s real (~30 cycles), states {states}")
    print(f"(a) project sweep, {os.cpu_count()} cores: {rate_a:8.1f} points/s")
    print(f"(b) loop of single engine runs:  {rate_b:8.1f} points/s")
    print(f"(c) solve_ivp baseline (rtol {b_rtol:g}): {rate_c:8.2f} points/s")
    print(f"(d) loop of bench/handwritten.py (rtol {h_rtol:g}): {rate_d:8.1f} points/s "
          f"({rate_d / rate_c:.0f}x the baseline, one core); a task's points in lanes in "
          f"this process run at {lane_rates[P.LANES] / rate_d:.2f} of its rate")
    print(f"dask, 1 worker: {dask_rates[1]:.1f} points/s; 2 workers: {dask_rates[2]:.1f} "
          f"points/s ({n_d} points each)")
    result(points_per_s=round(rate_a, 2), speedup_vs_baseline=round(rate_a / rate_c, 1),
           seconds=round(t_a, 3), warm_seconds=round(t_w, 3),
           warm_points_per_s=round(n_w / t_w, 2),
           warm_speedup_vs_baseline=round(n_w / t_w / rate_c, 1),
           loop_points_per_s=round(rate_b, 2), baseline_points_per_s=round(rate_c, 3),
           speedup_vs_loop=round(rate_a / rate_b, 2), baseline_rtol=b_rtol, engine_rtol=e_rtol,
           handwritten_loop_points_per_s=round(rate_d, 2),
           handwritten_loop_vs_baseline=round(rate_d / rate_c, 1),
           lanes_over_handwritten=round(lane_rates[P.LANES] / rate_d, 3),
           dask_1_points_per_s=round(dask_rates[1], 2),
           dask_2_points_per_s=round(dask_rates[2], 2),
           dask_2_over_1=round(dask_rates[2] / dask_rates[1], 2), points=n_a,
           autoscale_overhead=round(overhead, 2), rescaled_points=rescaled,
           lanes_points_per_s=round(lane_rates[P.LANES], 2),
           one_at_a_time_points_per_s=round(lane_rates[1], 2),
           lanes_speedup=round(lane_rates[P.LANES] / lane_rates[1], 2),
           speedup_per_round=[round(x, 1) for x in per_round])


if __name__ == "__main__":
    main()
