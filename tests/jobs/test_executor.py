"""The local pool's workers: ``LocalExecutor.ready`` waits until each has started.

A pool starts its workers on demand, and a worker takes tasks only once its initializer
(:func:`beac.jobs.points.warm`: the compiled kernel loaded) is done, which takes a
second or more.  A service (or a benchmark) that wants every worker able to compute
before its clock starts waits for each to have answered.
"""

from __future__ import annotations

from beac.jobs.executor import LocalExecutor, _pid_after


def test_ready_returns_once_every_worker_has_answered() -> None:
    ex = LocalExecutor(2)
    try:
        assert not ex.ready(timeout=0.0)            # no worker has answered yet
        assert ex.ready(timeout=120.0)
        procs = ex._pool._processes
        assert len(procs) == 2 and all(p.is_alive() for p in procs.values())
        # both take work now: two tasks of a second each run side by side
        answered = set(ex._pool.map(_pid_after, [1.0, 1.0]))
        assert answered == set(procs)
    finally:
        ex.close()
