"""The job runner: feeds pending points to an executor and stores what comes back.

One dispatcher thread looks at the store's unfinished jobs (oldest first),
hands batches of pending points to the executor (at most two batches per
worker in flight), and each batch's completion writes its results in one
transaction.  Everything the runner knows is in the store, so a restarted
process picks up where a killed one stopped: a point in flight at the kill
is still ``pending`` and is computed again; a stored point is never written
twice (see :mod:`beac.jobs.store`).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .points import DEFAULT_POINT_WALL_S, patch_key
from .store import FINAL, JobStore

log = logging.getLogger("beac.jobs")

MAX_CRASHES = 3
"""Times a point may take its worker down before it is marked failed."""
MAX_BATCH = 32
"""Points per task at most while a job's cost per point is not yet known."""
MAX_TASK_S = 2.0
"""Wall seconds of points a task is sized to carry at most, once their cost is known, and
the time after which a task hands back the points it has not begun (points cost what
they cost, known or not): a sweep's progress is stored about this often per worker, and
a worker that dies loses little more."""
COSTS = 64
"""Kinds of point (patch, duration, tolerance) whose cost the runner keeps."""
TASK_COST_SHARE = 0.05
"""The share of a task's time its executor's cost per task may take at most: a task
carries at least ``task_cost_s / TASK_COST_SHARE`` seconds of points."""
HELD = 4
"""How many of a job's last tasks the runner keeps (when each went out, its points, when
it came back), for each worker: what :meth:`JobRunner._last_round` foresees the workers'
ends from."""
LAST_ROUND = 1.5
"""A sweep's last round (see :meth:`JobRunner._last_round`): the points left once they are
at most this many tasks a worker."""
HAND_BACK_TASKS = 2
"""A task's points not begun are handed back, when asked (see
:meth:`JobRunner._hand_back`), if they take at least this many of its executor's costs per
task.  Shared by two workers, points that take ``r`` end after about ``r / 2`` and a
task's cost, which is sooner than ``r`` from two costs on."""
SPREAD_POINTS = 2048
"""A sweep with at most this many points not yet handed out gets its tasks spread over
all of them (see :func:`spread`); a larger one takes them in order until it is this
small (reading the indices of all its pending points at every dispatch would cost the
server more than even tasks save: 2.7 ms for 4,096 points)."""


def spread(pend: list[int], per: int, n: int) -> list[list[int]]:
    """Up to ``n`` tasks of ``per`` of the points ``pend`` (indices, in the store's
    order), each taking points spread evenly over all of ``pend`` rather than a run of
    neighbours.

    Neighbours on a sweep's grid cost about the same, and points far apart can differ by
    10 % or more (a higher fuel runs more cycles in the same time): the last tasks of a
    sweep, one a worker, made of runs of neighbours, end that much apart, and one worker
    idles while the other finishes.  Spread, every task holds the same mixture.
    """
    m = min(len(pend), per * n)
    if m == 0:
        return []
    k = math.ceil(m / per)
    tasks: list[list[int]] = [[] for _ in range(k)]
    for j in range(m):
        # dealt out to the tasks back and forth (0, 1, .., k-1, k-1, .., 0, 0, ..), so that
        # no task always gets the first of each k neighbours
        r, c = divmod(j, k)
        tasks[k - 1 - c if r % 2 else c].append(pend[j * len(pend) // m])
    return tasks


def _guided(n_pending: int, workers: int) -> int:
    """Guided self-scheduling's task: a quarter of each worker's share of what is left."""
    return math.ceil(n_pending / (4 * workers))


def _makespan(held: list[list[Any]], tasks: list[int], workers: int,
              point_s: float, task_s: float, now: float) -> float:
    """When ``workers`` workers would finish ``tasks`` (their points) handed out ``now``,
    after a job's last tasks ``held`` (when each was handed out, its points, when it came
    back or None), each task taken in turn by the first worker free, at ``point_s`` a
    point and ``task_s`` a task."""
    free = [-math.inf] * workers
    for at, n, back in [*held, *([now, n, None] for n in tasks)]:
        k = free.index(min(free))
        free[k] = back if back is not None else max(free[k], at) + task_s + n * point_s
    return max(free)


def _kind_of(req: dict[str, Any]) -> str:
    """What a point's cost is kept by: its patch, how long it runs, at what tolerance, and
    whether it is rescaled when it overloads."""
    return (f"{patch_key(req.get('patch'), req.get('patch_text'))} "
            f"until={req['until_computer_s']!r} rtol={req.get('rtol')!r} "
            f"autoscale={bool(req.get('autoscale'))}")


class JobRunner:
    def __init__(self, store: JobStore, executor_factory: Callable[[], Any], *,
                 point_wall_s: float | None = DEFAULT_POINT_WALL_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        """``clock`` (seconds) times the tasks, to foresee when the workers finish them
        (:meth:`_last_round`)."""
        self.store = store
        self.point_wall_s = point_wall_s
        self._clock = clock
        self._factory = executor_factory
        self._futures: dict[str, set[Any]] = {}
        self._executor: Any = None
        self._cv = threading.Condition()
        self._inflight: dict[str, set[int]] = {}
        # a job's last tasks: when each was handed out, its points, when it came back
        self._held: dict[str, list[list[Any]]] = {}
        self._tasks = 0
        self._sent = 0          # tasks handed out; and their count at the last hand-back
        self._sent_at_hand_back = -1
        self._crashes: dict[tuple[str, int], int] = {}
        # wall seconds a point takes, by kind of point: the mean and the largest of the
        # last batch (of the COSTS kinds run last)
        self._costs: dict[str, tuple[float, float]] = {}
        self._stop = False
        self._thread: threading.Thread | None = None

    # -- life -------------------------------------------------------------------------
    def start(self) -> None:
        with self._cv:
            if self._thread is not None:
                return
            self._stop = False
            self._thread = threading.Thread(target=self._loop, name="beac-jobs", daemon=True)
            self._thread.start()

    def wake(self) -> None:
        self.start()
        with self._cv:
            self._cv.notify_all()

    def stop(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify_all()
            thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=10)
        if self._executor is not None:
            self._executor.close()
            self._executor = None

    @property
    def executor(self) -> Any:
        if self._executor is None:
            self._executor = self._factory()
        return self._executor

    # -- dispatch ---------------------------------------------------------------------
    def _loop(self) -> None:
        while True:
            with self._cv:
                if self._stop:
                    return
            try:
                busy = self._dispatch()
            except Exception:  # keep the runner alive; the job records the failure
                log.exception("job dispatch failed")
                busy = False
            with self._cv:
                if self._stop:
                    return
                self._cv.wait(timeout=0.05 if busy else 0.5)

    def _dispatch(self) -> bool:
        jobs = self.store.active()
        if not jobs:
            return False
        ex = self.executor
        capacity = 2 * ex.workers
        submitted = False
        all_out = True          # every pending point of every job is in a task
        for job in jobs:
            with self._cv:
                free = capacity - self._tasks
                inflight = set(self._inflight.get(job["id"], ()))
            if free <= 0:
                all_out = False
                break
            jid = job["id"]
            if job["status"] == "queued":
                self.store.set_status(jid, "running")
            req = job["request"]
            run = job["kind"] == "run"
            per = 1 if run else self._batch_size(req, job["n_pending"], ex)
            window = len(inflight) + free * per
            if not run and job["n_pending"] - len(inflight) <= SPREAD_POINTS:
                window = job["n_pending"]
            pend = [i for i in self.store.pending(jid, window) if i not in inflight]
            if not pend:
                if not inflight:
                    self.store.finish_if_complete(jid)
                continue
            all_out = False
            tasks = free
            last = None if run or len(pend) < job["n_pending"] - len(inflight) else (
                self._last_round(jid, req, len(pend), job["n_pending"], per, ex))
            if last is not None:
                # all of them now, past the free slots: the workers take them as they
                # finish what they hold
                per, tasks = last
            chosen = spread(pend, per, tasks)
            params = self.store.params(jid, [i for idxs in chosen for i in idxs])
            for batch in ([(i, params[i]) for i in idxs] for idxs in chosen):
                task = {"patch": req.get("patch"), "patch_text": req.get("patch_text"),
                        "settings": req.get("settings", {}), "until": req["until_computer_s"],
                        "sample_dt": req.get("sample_dt") if run else None,
                        "rtol": req.get("rtol"), "points": batch, "arrays": run,
                        "wall_s": self.point_wall_s,
                        "cancel": ex.cancel_source(jid, self.store.path),
                        "budget_s": None if run else MAX_TASK_S,
                        "hand_back_s": HAND_BACK_TASKS * getattr(ex, "task_cost_s", 0.0),
                        "autoscale": bool(req.get("autoscale"))}
                idxs = {i for i, _ in batch}
                with self._cv:
                    self._inflight.setdefault(jid, set()).update(idxs)
                    held = self._held.setdefault(jid, [])
                    held.append([self._clock(), len(idxs), None])
                    del held[:-HELD * ex.workers]
                    self._tasks += 1
                    self._sent += 1
                free -= 1
                submitted = True
                try:
                    fut = ex.submit(task)
                except Exception as exc:
                    self._finish(jid, idxs, None, exc, req)
                    continue
                with self._cv:
                    self._futures.setdefault(jid, set()).add(fut)
                fut.add_done_callback(
                    lambda f, j=jid, s=idxs, r=req: self._finish(j, s, f, None, r))
        if all_out and not submitted:
            self._hand_back(ex)
        return submitted

    def _hand_back(self, ex: Any) -> None:
        """Every pending point is out and a worker idles: ask the running tasks to hand
        back the points they have not begun (after their present lane group, where those
        are worth ``HAND_BACK_TASKS`` costs per task: ``run_batch``).  The runner hands
        them out again, to every worker (the last round, :meth:`_last_round`).

        The last round's tasks are sized for workers of one speed, and the workers of a
        machine or a cluster are not: two Dask workers on two cores ran the same points
        10-40 % apart, and the faster idled 4-10 % of a sweep's time at its end (measured
        by ``bench/sweep_tasks.py``).  Asked only when a worker idles, the hand-back
        costs nothing where the workers end together; it is asked again only once new
        tasks have gone out."""
        hand_back = getattr(ex, "hand_back", None)
        with self._cv:
            if (hand_back is None or not 0 < self._tasks < ex.workers
                    or self._sent == self._sent_at_hand_back):
                return
            self._sent_at_hand_back = self._sent
        try:
            hand_back()
        except Exception:  # the tasks run to their end, as without it
            log.exception("asking the workers to hand back their points failed")

    def _batch_size(self, req: dict[str, Any], n_pending: int, ex: Any) -> int:
        """Points per task of a sweep with ``n_pending`` points left.

        Guided self-scheduling: a quarter of each worker's share of what is left, so that
        the tasks shrink as the sweep ends and the workers finish together.  Once the
        cost of such a point is known (from the last batch of points of the same patch,
        duration and tolerance, in this sweep or an earlier one), a task carries at least
        enough points that the executor's own cost per task (``task_cost_s``: pickling,
        the store, and for Dask the scheduler's round trips) is ``TASK_COST_SHARE`` of it,
        and at most ``MAX_TASK_S`` of them at the last batch's dearest point (the bound
        wins); before that, at most ``MAX_BATCH`` points.  Where the cost per point jumps
        from one batch to the next (a region of points that halt at once, then points that
        run), a task sized from the cheap ones would be far too long: it stops itself after
        ``MAX_TASK_S`` (``budget_s``, see :func:`beac.jobs.points.run_batch`) and its
        other points go out again.
        """
        guided = _guided(n_pending, ex.workers)
        cost = self._costs.get(_kind_of(req))
        if cost is None:
            return max(1, min(MAX_BATCH, guided))
        mean_s, max_s = (max(c, 1e-6) for c in cost)
        least = math.ceil(getattr(ex, "task_cost_s", 0.0) / TASK_COST_SHARE / mean_s)
        most = max(1, int(MAX_TASK_S / max_s))
        return max(1, min(most, max(least, guided)))

    def _last_round(self, jid: str, req: dict[str, Any], rest: int, n_pending: int,
                    per: int, ex: Any) -> tuple[int, int] | None:
        """A sweep's last round, as ``(points per task, tasks)``, or None if the ``rest``
        points left (none of them handed out) are not yet its last round.

        While the tasks shrink with what is left (guided self-scheduling, see
        :meth:`_batch_size`), the workers finish together.  Once a task's least size
        stops them shrinking, tasks of ``per`` as they come leave a short task at the end,
        or a task more for one worker than for the others, and some workers idle while
        the others finish theirs (35-75 ms of one of two Dask workers in a sweep of 400
        pescara points, measured; on three, a third of the sweep's time, simulated).
        So once the rest (``n_pending`` less what is in flight) is at most ``LAST_ROUND``
        tasks a worker, it goes out at once, in tasks of one size, as many of them (one
        to two a worker) as end the sweep soonest.  When that is, is foreseen from the
        job's last tasks (when each went out, and came back) and the points' cost, the
        workers taking the tasks in turn (:func:`_makespan`).  The tasks may be somewhat
        larger than ``per`` (the executor's cost per task is then a smaller share of
        them) or smaller (a task's cost more for a worker that would otherwise idle).
        Only once the points' cost is known, and not past ``MAX_TASK_S`` of them at the
        dearest.
        """
        with self._cv:
            cost = self._costs.get(_kind_of(req))
            held = list(self._held.get(jid, ()))
        if (cost is None or rest > LAST_ROUND * ex.workers * per
                or _guided(n_pending, ex.workers) >= per):
            return None
        point_s, task_s = max(cost[0], 1e-9), getattr(ex, "task_cost_s", 0.0)
        now = self._clock()
        best = None
        for tasks in range(1, 2 * ex.workers + 1):
            size = math.ceil(rest / tasks)
            if size * max(cost[1], 1e-6) > MAX_TASK_S:
                continue
            sizes = [rest // tasks + (k < rest % tasks) for k in range(tasks)]
            end = _makespan(held, sizes, ex.workers, point_s, task_s, now)
            if best is None or end < best[0] * (1 - 1e-9):
                best = (end, size, tasks)
        return None if best is None else best[1:]

    def _learn(self, req: dict[str, Any], results: list[tuple[int, str, dict[str, Any]]]
               ) -> None:
        """Keep the wall seconds of a batch's finished points: their mean (what the
        executor's cost per task is weighed against) and their largest (what a task's time
        is bounded with: a sweep's points differ in cost, a point that halts early costing
        a fraction of one that runs)."""
        spent = [float(r["seconds"]) for _, status, r in results
                 if status == "done" and isinstance(r.get("seconds"), (int, float))]
        if spent:
            key = _kind_of(req)
            with self._cv:
                self._costs.pop(key, None)
                self._costs[key] = (sum(spent) / len(spent), max(spent))
                while len(self._costs) > COSTS:
                    del self._costs[next(iter(self._costs))]

    def _finish(self, jid: str, idxs: set[int], fut: Any, err: BaseException | None,
                req: dict[str, Any]) -> None:
        results: list[tuple[int, str, dict[str, Any]]]
        with self._cv:
            futs = self._futures.get(jid)
            if futs is not None:
                futs.discard(fut)
                if not futs:
                    self._futures.pop(jid, None)
        if self._stop or (fut is not None and fut.cancelled()):
            # shutting down (the points stay pending for the next start), or a batch of a
            # cancelled job that had not started
            with self._cv:
                self._forget(jid, idxs)
                self._tasks -= 1
                self._cv.notify_all()
            return
        try:
            if err is not None:
                raise err
            results = list(fut.result())
            self._learn(req, results)
        except Exception as exc:
            broken = type(exc).__name__ in ("BrokenProcessPool", "KilledWorker")
            if broken:
                # a worker died: try the points again on a fresh pool, give up after
                # MAX_CRASHES (a point that kills its worker every time)
                self._reset_executor()
                with self._cv:
                    for i in idxs:
                        self._crashes[(jid, i)] = self._crashes.get((jid, i), 0) + 1
                    retry = {i for i in idxs if self._crashes[(jid, i)] < MAX_CRASHES}
            else:
                retry = set()
            results = [(i, "failed", {"error": f"the worker failed: {type(exc).__name__}: "
                                               f"{exc}", "state": "error"})
                       for i in sorted(idxs - retry)]
        saved = None
        try:
            for i, (idx, status, res) in enumerate(results):
                arrays = res.pop("arrays", None)
                if arrays is not None:
                    # compressed outside the store's lock, under a name of its own; the
                    # store moves it into place with the result (or drops it)
                    saved = self.store.part_path(jid)
                    np.savez_compressed(saved, **arrays)
                results[i] = (idx, status, res)
            self.store.store_results(jid, results, saved)
            if self.store.finish_if_complete(jid) is not None:
                with self._cv:
                    for key in [k for k in self._crashes if k[0] == jid]:
                        del self._crashes[key]
        except Exception:
            log.exception("storing results of job %s failed", jid)
            if saved is not None:
                saved.unlink(missing_ok=True)
        finally:
            with self._cv:
                self._forget(jid, idxs)
                self._tasks -= 1
                self._cv.notify_all()

    def _forget(self, jid: str, idxs: set[int]) -> None:
        """Drop the points of a finished batch from the books (called holding the lock)."""
        for task in self._held.get(jid, ()):
            # (the oldest of its size still out: the workers take tasks in turn)
            if task[2] is None and task[1] == len(idxs):
                task[2] = self._clock()
                break
        left = self._inflight.get(jid, set()) - idxs
        if left:
            self._inflight[jid] = left
        else:
            self._inflight.pop(jid, None)
            self._held.pop(jid, None)

    def cancel(self, jid: str) -> None:
        """Stop the job's work: batches not started are dropped, running points stop at
        their next check (a fraction of a second), and nothing of theirs is stored.

        Call after the store marked the job cancelled.
        """
        with self._cv:
            futs = list(self._futures.get(jid, ()))
        for fut in futs:
            fut.cancel()
        if self._executor is not None:
            try:
                self._executor.cancel(jid)
            except Exception:  # the points still stop at the end; only later
                log.exception("signalling the cancel of job %s failed", jid)

    def _reset_executor(self) -> None:
        ex, self._executor = self._executor, None
        if ex is not None:
            try:
                ex.close()
            except Exception:  # pragma: no cover - closing a broken pool
                log.exception("closing the executor failed")

    def wait(self, jid: str, timeout: float) -> dict[str, Any] | None:
        """Block until job ``jid`` is finished or ``timeout`` passes; returns the job."""
        end = time.monotonic() + timeout
        while True:
            job = self.store.get(jid)
            if job is None or job["status"] in FINAL or time.monotonic() >= end:
                return job
            with self._cv:
                self._cv.wait(timeout=0.05)
