"""How the job runner cuts a sweep into tasks (``JobRunner._batch_size``).

An executor that records the tasks it is given and answers each at once: every point
says it took ``POINT_S`` wall seconds.  What the tasks must satisfy comes from what they
are for, not from the rule that sizes them:

* a task's points cost at least ``task_cost_s / TASK_COST_SHARE`` (the executor's own cost
  per task is at most that share of the task), except the sweep's last few tasks when
  fewer points are left;
* a task's points cost at most ``MAX_TASK_S`` (progress is stored that often per worker);
* before any point's cost is known, a task holds at most ``MAX_BATCH`` points;
* the workers finish a sweep together, even where the points' cost varies over its grid
  (every task of a sweep of a few thousand points holds a spread of the grid);
* every point is run once and stored once.
"""

from __future__ import annotations

import heapq
import itertools
import threading
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import pytest

from beac.jobs import runner as R
from beac.jobs.points import LANES
from beac.jobs.store import JobStore


class RecordingExecutor:
    """Runs no engine: each point of a task is 'done' having taken ``point_s`` seconds."""

    name = "recording"

    def __init__(self, workers: int, task_cost_s: float, point_s: float,
                 cost: Callable[[int], float] | None = None) -> None:
        self.workers = workers
        self.task_cost_s = task_cost_s
        self.point_s = point_s
        self.cost = cost or (lambda idx: point_s)
        self.tasks: list[list[int]] = []
        self.returned: list[float] = []     # seconds of points each task ran
        self._lock = threading.Lock()

    def submit(self, task: dict[str, Any]) -> Future:
        fut: Future = Future()
        # as run_batch does: past the task's budget, the points not begun go back
        done: list[tuple[int, str, dict[str, Any]]] = []
        spent = 0.0
        for i, _ in task["points"]:
            if done and task.get("budget_s") is not None and spent > task["budget_s"]:
                break
            spent += self.cost(i)
            done.append((i, "done", {"state": "ok", "seconds": self.cost(i)}))
        with self._lock:
            self.tasks.append([i for i, _ in task["points"]])
            self.returned.append(spent)
        # answered from another thread, as a pool's callbacks are
        threading.Timer(0.001, fut.set_result, (done,)).start()
        return fut

    def cancel_source(self, jid: str, store_path: Path) -> dict[str, Any]:
        return {}

    def cancel(self, jid: str) -> None:
        pass

    def close(self) -> None:
        pass


def sweep(tmp_path: Path, n: int, ex: RecordingExecutor, until: float = 320.0
          ) -> tuple[JobStore, dict[str, Any]]:
    store = JobStore(tmp_path)
    job, _ = store.create("sweep", {"patch": "pescara", "until_computer_s": until},
                          "h", [{"fuel_energy": 30000.0 + i} for i in range(n)])
    runner = R.JobRunner(store, lambda: ex)
    runner.start()
    try:
        done = runner.wait(job["id"], 60.0)
    finally:
        runner.stop()
    assert done is not None and done["status"] == "done", done
    return store, job


@pytest.mark.parametrize("workers, task_cost_s, point_s, n", [
    (2, 5e-3, 2.4e-3, 400),     # a Dask cluster, pescara's points of 30 cycles
    (2, 1.5e-3, 2.4e-3, 400),   # the local pool, the same points
    (4, 5e-3, 1e-4, 3000),      # cheap points: tasks far above MAX_BATCH
])
def test_a_task_carries_twenty_times_its_own_cost(tmp_path: Path, workers: int,
                                                   task_cost_s: float, point_s: float,
                                                   n: int) -> None:
    ex = RecordingExecutor(workers, task_cost_s, point_s)
    store, job = sweep(tmp_path, n, ex)
    ran = sorted(i for t in ex.tasks for i in t)
    assert ran == list(range(n))                      # every point once
    rows = store.points(job["id"])
    assert [r["status"] for r in rows] == ["done"] * n
    least = task_cost_s / 0.05                          # the executor's cost ≤ 5 % of a task
    first_wave = 2 * workers                            # sized before any cost was known
    assert all(len(t) <= R.MAX_BATCH for t in ex.tasks[:first_wave])
    assert len(ex.tasks) > first_wave, ex.tasks
    last = last_round(ex.tasks)
    for k, t in enumerate(ex.tasks):
        if first_wave <= k < len(ex.tasks) - len(last):  # sized from the cost
            assert len(t) * point_s >= least * (1 - 1e-9), (len(t), ex.tasks)
        assert len(t) * point_s <= R.MAX_TASK_S
    # far fewer tasks than one per point: the Dask case is 400 points in about ten tasks
    assert len(ex.tasks) <= first_wave + n * point_s / least + 3 * workers


def last_round(tasks: list[list[int]]) -> list[list[int]]:
    """The trailing tasks of one size (within a point): the last round, which may hold
    less than twenty times a task's cost (the rest shared by every worker)."""
    k = len(tasks) - 1
    while k > 0 and abs(len(tasks[k - 1]) - len(tasks[-1])) <= 1:
        k -= 1
    return tasks[k:]


class SimulatedPool(RecordingExecutor):
    """``workers`` workers that take the tasks first come, first served, as a process pool
    or a Dask cluster's scheduler hands them out, in simulated time: a task takes its
    points' cost (times its worker's ``pace``) and ``task_cost_s`` besides.  The runner
    is driven from here, without its thread: it hands out tasks, the next task to end
    ends, it hands out more.  Asked to hand back, a running task ends after its lane
    group under way, with the points it has begun, if the others would take it at least
    the task's ``hand_back_s``, as ``run_batch`` does."""

    def __init__(self, workers: int, task_cost_s: float, cost: Callable[[int], float],
                 pace: list[float] | None = None) -> None:
        super().__init__(workers, task_cost_s, 0.0, cost)
        self.pace = pace or [1.0] * workers
        self.now = 0.0
        self.free = [0.0] * workers              # when each worker is next idle
        self.busy = [0.0] * workers              # its time in tasks
        self.queue: list[tuple[list[int], Future, float]] = []
        # (end, order, future, points it runs, worker, start, hand_back_s)
        self.ends: list[tuple[float, int, Future, list[int], int, float, float]] = []
        self.order = itertools.count()
        self.hand_backs = 0
        self.ran: list[int] = []                 # the points run, as their tasks end

    def submit(self, task: dict[str, Any]) -> Future:
        fut: Future = Future()
        self.tasks.append([i for i, _ in task["points"]])
        self.queue.append((self.tasks[-1], fut, task["hand_back_s"]))
        return fut

    def _took(self, w: int, idxs: list[int]) -> float:
        return self.pace[w] * sum(map(self.cost, idxs))

    def _start(self) -> None:
        while self.queue:
            idle = [w for w in range(self.workers) if self.free[w] <= self.now]
            if not idle:
                return
            w = idle[0]
            idxs, fut, least = self.queue.pop(0)
            self.free[w] = self.now + self.task_cost_s + self._took(w, idxs)
            heapq.heappush(self.ends, (self.free[w], next(self.order), fut, idxs, w,
                                       self.now, least))

    def hand_back(self) -> None:
        self.hand_backs += 1
        cut = []
        for end, order, fut, idxs, w, start, least in self.ends:
            t, k = start + self.task_cost_s, 0
            while k < len(idxs) and (k == 0 or t < self.now):    # groups begun by now
                t += self._took(w, idxs[k:k + LANES])
                k += LANES
            if self._took(w, idxs[k:]) >= least:
                end, idxs = t, idxs[:k]
                self.free[w] = end
            cut.append((end, order, fut, idxs, w, start, least))
        heapq.heapify(cut)
        self.ends = cut

    def clock(self) -> float:
        return self.now

    def run(self, runner: R.JobRunner) -> float:
        """The sweep's makespan."""
        runner._dispatch()
        self._start()
        while self.ends:
            self.now, _, fut, idxs, w, start, _ = heapq.heappop(self.ends)
            self.busy[w] += self.now - start
            self.ran += idxs
            fut.set_result([(i, "done", {"state": "ok", "seconds": self.cost(i)})
                            for i in idxs])
            runner._dispatch()
            self._start()
        return self.now


@pytest.mark.parametrize("n, workers", [(400, 2), (400, 3), (200, 2), (1000, 2), (3000, 4)])
@pytest.mark.parametrize("ramp", [0.0, 0.5])
@pytest.mark.parametrize("slow", [1.0, 1.25])
def test_the_workers_finish_a_sweep_together(tmp_path: Path, n: int, workers: int,
                                             ramp: float, slow: float) -> None:
    """Points of 2 ms, equal or growing by half across the grid (pescara's dearest run
    more cycles in the same time), on a Dask cluster (15 ms a task), on workers of one
    speed or with one of them ``slow`` times slower (two Dask workers of a machine of two
    cores ran the same points 10-40 % apart).  The workers are idle for at most 3 % of
    the sweep's time between them (5 % with a slow one), counted from the makespan and
    their time in tasks (its points and its tasks' cost).  (Handed out as runs of
    neighbours in tasks of the size that carries twenty times a task's cost, 400 points
    on two workers left them idle 3-4 % of the time; on three, 30 %: a last task of 77
    points beside one of 131; 3,000 on four, 7-8 %.  With one worker 25 % slower and no
    hand-back of the points not begun (``JobRunner._hand_back``), 6.6-12.5 % in every
    case but 3,000 points of one cost on four; 400 points on two ended at 545 ms, 35 ms
    later.)"""
    ex = SimulatedPool(workers, 15e-3, lambda i: 2e-3 * (1 + ramp * i / n),
                       pace=[slow] + [1.0] * (workers - 1))
    store = JobStore(tmp_path)
    job, _ = store.create("sweep", {"patch": "pescara", "until_computer_s": 320.0},
                          "h", [{"fuel_energy": 30000.0 + i} for i in range(n)])
    makespan = ex.run(R.JobRunner(store, lambda: ex, clock=ex.clock))
    assert store.get(job["id"])["status"] == "done"
    assert sorted(ex.ran) == list(range(n))                          # every point once
    idle = workers * makespan - sum(ex.busy)
    bound = 0.03 if slow == 1.0 else 0.05
    assert idle <= bound * workers * makespan, (idle, [len(t) for t in ex.tasks])
    if n <= R.SPREAD_POINTS:            # each task spans the grid (save those that take
        seen: set[int] = set()          # points handed back: they span what was left)
        for t in ex.tasks:
            if seen.isdisjoint(t):
                assert max(t) - min(t) >= 0.8 * n, t
            seen.update(t)


def test_slow_points_are_stored_every_couple_of_seconds(tmp_path: Path) -> None:
    """Points of a second each: once that is known, a task holds two of them at most (it
    held up to MAX_BATCH = 32, half a minute of work, before the cost was measured)."""
    ex = RecordingExecutor(2, 5e-3, 1.0)
    sweep(tmp_path, 200, ex)
    assert len(ex.tasks[0]) == 25                        # 200 / (4 × 2 workers)
    assert max(len(t) for t in ex.tasks[4:]) == 2      # MAX_TASK_S = 2 s of points


def test_a_task_of_points_of_unequal_cost_is_sized_by_its_dearest(tmp_path: Path) -> None:
    """A batch came back with points that halted at once (10 ms) and points that ran (1 s):
    by their mean a task could take three points, two of them dear (over 2 s); sized by
    the dearest it takes two."""
    ex = RecordingExecutor(2, 5e-3, 0.0)
    runner = R.JobRunner(JobStore(tmp_path), lambda: ex)
    req = {"patch": "pescara", "until_computer_s": 320.0}
    runner._learn(req, [(0, "done", {"seconds": 0.01}), (1, "done", {"seconds": 1.0}),
                        (2, "failed", {"error": "a point that failed is not a cost"})])
    assert runner._batch_size(req, 120, ex) == 2


def test_a_task_sized_from_cheap_points_hands_back_what_it_has_not_begun(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """200 points that halt at once (0.1 ms), then 300 that run (0.7 s), in a sweep too
    large to spread (as one of more than SPREAD_POINTS is until its end): the tasks sized
    from the cheap ones hold hundreds of points, hours of work.  Each stops after
    MAX_TASK_S and one more point, and every point is still run and stored once."""
    monkeypatch.setattr(R, "SPREAD_POINTS", 0)
    ex = RecordingExecutor(2, 1.5e-3, 0.0, cost=lambda i: 1e-4 if i < 200 else 0.7)
    store, job = sweep(tmp_path, 500, ex)
    assert max(len(t) for t in ex.tasks) > 100          # sized from the cheap points
    assert max(ex.returned) <= R.MAX_TASK_S + 0.7
    rows = store.points(job["id"])
    assert [r["idx"] for r in rows] == list(range(500))
    assert all(r["status"] == "done" for r in rows)


def test_the_next_sweep_of_a_patch_starts_with_its_known_cost(tmp_path: Path) -> None:
    """A second sweep of the same patch and tolerance sizes its first tasks from the cost
    the first sweep measured; another tolerance or duration is another kind of point."""
    ex = RecordingExecutor(2, 5e-3, 2.4e-3)
    store = JobStore(tmp_path)
    runner = R.JobRunner(store, lambda: ex)
    runner.start()
    try:
        for _ in range(2):
            ex.tasks.clear()
            job, _ = store.create("sweep", {"patch": "pescara", "until_computer_s": 320.0},
                                  "h", [{"fuel_energy": 3e4 + i} for i in range(400)])
            assert runner.wait(job["id"], 60.0)["status"] == "done"
        second = list(ex.tasks)
        ex.tasks.clear()
        job, _ = store.create("sweep", {"patch": "pescara", "until_computer_s": 320.0,
                                        "rtol": 1e-8}, "h2",
                              [{"fuel_energy": 3e4 + i} for i in range(400)])
        assert runner.wait(job["id"], 60.0)["status"] == "done"
        other = list(ex.tasks)
        ex.tasks.clear()
        job, _ = store.create("sweep", {"patch": "pescara", "until_computer_s": 3.2},
                              "h3", [{"fuel_energy": 3e4 + i} for i in range(400)])
        assert runner.wait(job["id"], 60.0)["status"] == "done"
        shorter = list(ex.tasks)
    finally:
        runner.stop()
    assert len(second[0]) == 50                         # 400 / (4 × 2), not MAX_BATCH
    assert len(other[0]) == R.MAX_BATCH                 # another tolerance: not yet known
    assert len(shorter[0]) == R.MAX_BATCH               # another duration: not yet known
