"""Where a sweep's workers lose time: each task of bench/sweep.py's sweep timed inside its
worker.

The sweep of ``bench/sweep.py`` (400 points of pescara, 30 cycles each) runs on the local
pool (two workers) and on Dask LocalClusters of one and two workers (both clusters up at
once and their sweeps interleaved, as there, configured as compose.yaml configures its
Dask services).  Every task is timed by the worker that runs it (``bench/_tasks.py``), and
each sweep's worker time (workers × the span from its first task's start to its last
task's end) is split into:

* ``busy``: inside tasks;
* ``tail``: a worker idle after its last task while another still runs one (the last
  round's imbalance);
* ``gaps``: idle before its first task or between tasks (dispatch, results, the store);

and ``cpu_share`` is the CPU seconds of the workers' processes over their busy seconds: the
part of its task time a worker was given a core, below 1 where the machine's cores are
shared with more busy processes than it has (with a pip install running beside the
sweeps, the two local workers read 64 %).  A worker's process has threads besides its
task's, so one Dask worker alone reads about 102 %.  Per point: the tasks' wall time
(``point_ms``) and the CPU time of the thread that ran each (``task_cpu_ms``); and
``others_share``, the CPU of a worker's other threads over its busy time.

Figures are medians over ``--repeat`` sweeps of each kind.  Usage:
``python bench/sweep_tasks.py [--points 400] [--repeat 4]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from collections import defaultdict
from contextlib import ExitStack
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
# the workers import _tasks too: the local pool's inherit sys.path, Dask's PYTHONPATH
os.environ["PYTHONPATH"] = os.pathsep.join(
    p for p in (str(HERE), os.environ.get("PYTHONPATH")) if p)
import _tasks  # noqa: E402
from _common import result  # noqa: E402
from beac.jobs import executor as E  # noqa: E402
from sweep import dask_clusters, timed_sweep  # noqa: E402

RTOL = 1e-5      # the engine's tolerance in bench/sweep.py (its loosest within 1e-4)


def _local_submit(self: E.LocalExecutor, task: dict) -> object:
    return self._pool.submit(_tasks.timed_batch, task)


def _dask_submit(self: E.DaskExecutor, task: dict) -> object:
    return self._client.submit(_tasks.timed_batch, task, pure=False)


E.LocalExecutor.submit = _local_submit  # type: ignore[method-assign]
E.DaskExecutor.submit = _dask_submit    # type: ignore[method-assign]


def split(lines: list[str], workers: int) -> dict[str, float]:
    """A sweep's worker time split as the module says, from its tasks' log lines."""
    tasks: dict[str, list[tuple[float, float, float, int, float]]] = defaultdict(list)
    for ln in lines:
        pid, t0, t1, cpu, n, own = ln.split()
        tasks[pid].append((float(t0), float(t1), float(cpu), int(n), float(own)))
    start = min(t[0] for ts in tasks.values() for t in ts)
    end = max(t[1] for ts in tasks.values() for t in ts)
    span = end - start
    total = workers * span
    busy = sum(t[1] - t[0] for ts in tasks.values() for t in ts)
    cpu = sum(t[2] for ts in tasks.values() for t in ts)
    own = sum(t[4] for ts in tasks.values() for t in ts)
    points = sum(t[3] for ts in tasks.values() for t in ts)
    # a worker that ran no task idled through the whole sweep (counted as a gap)
    tail = sum(end - max(t[1] for t in ts) for ts in tasks.values())
    return {"span_s": span, "busy": busy / total, "tail": tail / total,
            "gaps": (total - busy - tail) / total, "cpu_share": cpu / busy,
            "point_ms": 1e3 * busy / points, "task_cpu_ms": 1e3 * own / points,
            "others_share": (cpu - own) / busy,
            "tasks": float(sum(len(ts) for ts in tasks.values())),
            "workers_used": float(len(tasks))}


def timed(log: Path, n: int, n_workers: int, **kw: object) -> dict[str, float]:
    log.write_text("")
    dt, got, _ = timed_sweep(n, RTOL, **kw)   # type: ignore[arg-type]
    if got != n:
        raise RuntimeError(f"the sweep stored {got} of its {n} points")
    out = split(log.read_text().splitlines(), n_workers)
    out["sweep_s"] = dt
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=400)
    ap.add_argument("--repeat", type=int, default=4)
    args = ap.parse_args()

    runs: dict[str, list[dict[str, float]]] = defaultdict(list)
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "tasks.log"
        os.environ["BEAC_TASK_LOG"] = str(log)
        # the local pool's sweeps first: a pool shut down after its sweep is still
        # exiting as the next sweep begins (the one Dask worker's cpu_share fell from
        # about 102 % to 70 % with the local pool's sweeps between the Dask ones)
        for _ in range(args.repeat):
            runs["local, 2 workers"].append(timed(log, args.points, 2, workers=2))
        with ExitStack() as stack:
            clusters = dask_clusters(stack, RTOL)
            for _ in range(args.repeat):
                for nw, address in clusters.items():
                    runs[f"dask, {nw} worker{'s' * (nw > 1)}"].append(
                        timed(log, args.points, nw, dask=address))

    med = {kind: {k: statistics.median(r[k] for r in rs) for k in rs[0]}
           for kind, rs in runs.items()}
    print(f"{args.points} points of pescara a sweep, medians of {args.repeat} sweeps; shares "
          "of the workers' time from the first task's start to the last task's end")
    print(f"{'':18} {'sweep s':>8} {'span s':>7} {'tasks':>6} {'busy':>6} {'tail':>6} "
          f"{'gaps':>6} {'cpu_share':>10} {'point ms':>9} {'task cpu ms':>12} {'others':>7}")
    for kind, m in med.items():
        print(f"{kind:18} {m['sweep_s']:8.3f} {m['span_s']:7.3f} {m['tasks']:6.0f} "
              f"{m['busy']:6.1%} {m['tail']:6.1%} {m['gaps']:6.1%} {m['cpu_share']:10.1%} "
              f"{m['point_ms']:9.2f} {m['task_cpu_ms']:12.2f} {m['others_share']:7.1%}")
    print("point ms: a task's wall time per point; task cpu ms: the CPU time per point of "
          "the thread that ran it; others: the CPU of the worker's other threads over its "
          "busy time")
    for kind, rs in runs.items():
        tails = ", ".join(format(r["tail"], ".1%") for r in rs)
        shares = ", ".join(format(r["cpu_share"], ".1%") for r in rs)
        print(f"{kind}: tail in each sweep {tails}; cpu_share {shares}")
    figures = {}
    for kind, m in med.items():
        key = kind.replace(", ", "_").replace(" workers", "").replace(" worker", "")
        for k in ("sweep_s", "busy", "tail", "gaps", "cpu_share", "point_ms", "task_cpu_ms",
                  "others_share"):
            figures[f"{key}_{k}"] = round(m[k], 4)
    result(points=args.points, repeat=args.repeat, **figures)


if __name__ == "__main__":
    main()
