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


def _collector_state() -> tuple[int, int, int]:
    """In a pool worker: the objects its warm-up froze, those the collector still tracks,
    and the frozen count after warming once more."""
    import gc

    from beac.jobs.points import warm

    frozen, tracked = gc.get_freeze_count(), len(gc.get_objects())
    warm()                      # (the Dask executor warms its workers again on each start)
    return frozen, tracked, gc.get_freeze_count()


def test_a_warmed_worker_has_its_objects_frozen_once() -> None:
    """A worker's warm-up leaves its modules, dispatchers and registries frozen out of
    the collector's way: most of what it holds is frozen, not tracked, and a second
    warm-up freezes nothing more (what a worker holds then is its work's, and stays
    collectable)."""
    ex = LocalExecutor(1)
    try:
        assert ex.ready(timeout=120.0)
        frozen, tracked, again = ex._pool.submit(_collector_state).result(timeout=120)
    finally:
        ex.close()
    assert frozen > 4 * tracked, (frozen, tracked)
    # freezing again would take in every object tracked then (a few may come and go)
    assert abs(again - frozen) < tracked / 10, (frozen, tracked, again)
