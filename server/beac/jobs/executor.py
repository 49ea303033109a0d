"""Where points run: a local process pool, or a Dask cluster.

Both take a task (see :mod:`beac.jobs.points`) and return a future with
``add_done_callback`` and ``result``.  The local pool starts one worker per
core with the ``spawn`` method (no locks or threads inherited from a server)
and warms numba's cache in each; Dask is used when an address is given, so a
department can point the console at its cluster (the workers need this
package installed).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from ..engine.errors import SettingError
from .points import hand_back_now, run_batch, use_hand_back_count, warm

PARENT_POLL_S = 1.0
"""How often (seconds) a pool's worker looks whether the process that started it lives."""


def exit_with_parent(parent: int) -> None:
    """In a pool's worker (its initializer): end this process within ``PARENT_POLL_S``
    once ``parent``, the process that made the pool, has gone (at once if it has already:
    a server killed while its workers start).  A server killed outright (``kill -9``)
    cannot shut its pools down: without this, its workers would finish their task for no
    one and then wait for work forever, holding the job store open."""
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(0)
    threading.Thread(target=watch, name="beac-parent-watch", daemon=True).start()


def _pool_worker(parent: int, hand_backs: Any) -> None:
    exit_with_parent(parent)
    use_hand_back_count(hand_backs)
    warm()


def _pid_after(seconds: float) -> int:
    """This worker's process id, after ``seconds`` (long enough that one worker cannot
    take every task of a round while another is still starting)."""
    time.sleep(seconds)
    return os.getpid()


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class LocalExecutor:
    name = "local"
    task_cost_s = 1.5e-3
    """Wall seconds a task costs beside its points: its dispatch, pickling and storing,
    about 1.5 ms (measured on a 400-point sweep of pescara)."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or default_workers()
        ctx = mp.get_context("spawn")
        # shared with the workers, which read it between a task's lane groups
        self._hand_backs = ctx.RawValue("q", 0)
        self._pool = ProcessPoolExecutor(self.workers, mp_context=ctx,
                                         initializer=_pool_worker,
                                         initargs=(os.getpid(), self._hand_backs))

    def submit(self, task: dict[str, Any]) -> Any:
        return self._pool.submit(run_batch, task)

    def hand_back(self) -> None:
        """Ask the running tasks to return the points they have not begun, after their
        present lane group, where those are worth it (see ``run_batch``): the runner
        hands them out again."""
        self._hand_backs.value += 1

    def ready(self, timeout: float = 120.0) -> bool:
        """Wait until every worker has started and run its initializer (loaded the
        compiled kernel; see :func:`beac.jobs.points.warm`); whether they all have within
        ``timeout`` seconds.  A worker takes tasks only once its initializer is done, so
        the workers are ready when each one has answered a task."""
        seen: set[int] = set()
        end = time.monotonic() + timeout
        while len(seen) < self.workers and time.monotonic() < end:
            seen.update(self._pool.map(_pid_after, [0.05] * (2 * self.workers)))
        return len(seen) >= self.workers

    def cancel_source(self, jid: str, store_path: Path) -> dict[str, Any]:
        """How a worker learns that job ``jid`` was cancelled: its status in the store."""
        return {"sqlite": str(store_path), "job": jid}

    def cancel(self, jid: str) -> None:
        """Nothing to signal: the workers read the cancelled status from the store."""

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


class DaskExecutor:
    name = "dask"
    task_cost_s = 15e-3
    """As :attr:`LocalExecutor.task_cost_s`, with Dask's own part: a task's round trips
    through the client, the scheduler and the worker, and its result fetched from the
    worker.  An empty task costs those processes about 7 ms of CPU between them on a
    LocalCluster of two workers (the local pool's, 0.4 ms), and a batch's results are
    stored besides; tasks sized from 15 ms gave two workers their best rate on pescara's
    points (tried: 5, 10, 15 and 25 ms), where 25 ms leaves too coarse a last round."""

    def __init__(self, address: str, timeout: float = 10.0) -> None:
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - a declared dependency
            raise SettingError("--dask needs the 'distributed' package", field="dask") from exc
        try:
            self._client = Client(address, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise SettingError(f"cannot reach the Dask scheduler at {address!r}: {exc}",
                               field="dask") from None
        info = self._client.scheduler_info()
        self.workers = max(1, sum(w.get("nthreads", 1) for w in info["workers"].values()))
        # load the compiled kernel on every worker now, as the local pool's initializer
        # does: the first batch on each worker then runs at full speed, and a worker
        # without this package fails here with a message rather than on every batch
        try:
            self._client.run(warm)
        except Exception as exc:
            self._client.close()
            raise SettingError(f"the Dask workers at {address!r} cannot run the engine "
                               f"({type(exc).__name__}: {exc}): install this package, with "
                               "the same version, on every worker", field="dask") from None

    def submit(self, task: dict[str, Any]) -> Any:
        return self._client.submit(run_batch, task, pure=False)

    def hand_back(self) -> None:
        """As :meth:`LocalExecutor.hand_back`: each worker's count is raised in its own
        memory (``Client.run``), so that a task reads it between its lane groups without
        a round trip to the scheduler."""
        self._client.run(hand_back_now)

    @staticmethod
    def _event_name(jid: str) -> str:
        return f"beac-cancel-{jid}"

    def cancel_source(self, jid: str, store_path: Path) -> dict[str, Any]:
        """Dask workers may not see the store's file: they watch an Event of the job."""
        return {"dask_event": self._event_name(jid)}

    def cancel(self, jid: str) -> None:
        """Set the job's Event: its running points stop at their next check."""
        from distributed import Event

        Event(self._event_name(jid), client=self._client).set()

    def close(self) -> None:
        self._client.close()


def make_executor(dask: str | None = None, workers: int | None = None) -> Any:
    return DaskExecutor(dask) if dask else LocalExecutor(workers)
