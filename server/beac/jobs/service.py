"""Jobs as the server and the CLI use them: validate, store, run, read back, render.

Every method that reads a job takes an ``owner``: the opaque string the job was
submitted with (say, a hash of the API key).  ``owner=None`` is the
administrator, who sees every job; any other owner sees only its own, and
another owner's job is reported exactly as a job that does not exist.

Reports and figures are made by :class:`~beac.jobs.renders.RenderPool`, in
its own worker processes: the ``async`` methods here await them without
holding a thread of the server.
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
import weakref
from pathlib import Path
from typing import Any, Literal

from ..engine.errors import BeacError, shown
from .executor import make_executor
from .renders import (
    DEFAULT_MAX_QUEUED_RENDERS,
    DEFAULT_RENDER_TIMEOUT_S,
    DEFAULT_RENDER_WORKERS,
    Refused,
    Rendered,
    RenderPool,
    check_figure_body,
    work_render_figure,
    work_run_plot,
    work_run_report,
    work_scale,
    work_sweep_map,
)
from .runner import JobRunner
from .spec import Limits, RunJobRequest, SweepRequest, validate_run, validate_sweep
from .store import FINAL, JobStore

log = logging.getLogger("beac.jobs")


class JobsBusy(BeacError):
    """Too many unfinished jobs: try later."""


class IdempotencyConflict(BeacError):
    """An Idempotency-Key reused with a different request."""


class JobNotFound(Refused, LookupError):
    """No such job (of this kind) that this owner may see: a 404."""


class JobNotDone(Refused):
    """A run's report or figure was asked for before the run is done: a 409."""


DEFAULT_MAX_RENDER_POINTS = 100_000

HEAVY_TABLE_ROWS = 2_000
"""A sweep of more points than this has a heavy table (a second of the server's CPU per
10,000 rows to read and write as JSON): one is built at a time, and kept."""
TABLE_CACHE_BYTES = 64 * 2**20
"""Bytes of heavy tables, written as JSON, the service keeps (the most recently used)."""
RUNNING_TABLE_S = 2.0
"""A running sweep's heavy table changes with every batch stored: it is built again at
most this often (wall seconds) per view, and a poll in between gets the last one built,
which shows the progress of when it was built."""


class TableCache:
    """Heavy sweep tables as sent, by what they show (a finished sweep's never changes),
    and the turn that lets one be built at a time: the building holds the interpreter
    lock in turns with the event loop, and several at once would starve it."""

    def __init__(self, max_bytes: int = TABLE_CACHE_BYTES,
                 running_s: float = RUNNING_TABLE_S) -> None:
        self.max_bytes = max_bytes
        self.running_s = running_s
        self._data: dict[Any, bytes] = {}
        self._latest: dict[Any, tuple[float, Any]] = {}     # view: (built at, key)
        self._lock = threading.Lock()
        # one lock per event loop, dropped with its loop
        self._turns: weakref.WeakKeyDictionary[Any, asyncio.Lock] = weakref.WeakKeyDictionary()

    def get(self, key: Any) -> bytes | None:
        with self._lock:
            data = self._data.pop(key, None)
            if data is not None:
                self._data[key] = data          # now the most recently used
            return data

    def recent(self, view: Any) -> bytes | None:
        """The table last built for ``view`` (a running sweep's), if that was at most
        ``running_s`` ago."""
        with self._lock:
            built, key = self._latest.get(view, (-math.inf, None))
            if time.monotonic() - built > self.running_s:
                return None
        return self.get(key)

    def put(self, key: Any, data: bytes, view: Any = None) -> None:
        """Keep ``data`` as the table ``key`` shows (and as the last one built of
        ``view``)."""
        with self._lock:
            if view is not None:
                self._latest.pop(view, None)
                self._latest[view] = (time.monotonic(), key)
                while len(self._latest) > 4096:
                    del self._latest[next(iter(self._latest))]
            self._data.pop(key, None)
            self._data[key] = data
            total = sum(len(d) for d in self._data.values())
            while total > self.max_bytes and len(self._data) > 1:
                total -= len(self._data.pop(next(iter(self._data))))

    def turn(self) -> asyncio.Lock:
        """The lock of the running event loop (a service may outlive one loop)."""
        loop = asyncio.get_running_loop()
        with self._lock:
            return self._turns.setdefault(loop, asyncio.Lock())


class JobService:
    def __init__(self, store_dir: str | Path, limits: Limits, *, max_active: int = 8,
                 workers: int | None = None, dask: str | None = None,
                 render_workers: int = DEFAULT_RENDER_WORKERS,
                 render_timeout_s: float = DEFAULT_RENDER_TIMEOUT_S,
                 max_queued_renders: int = DEFAULT_MAX_QUEUED_RENDERS,
                 max_render_points: int = DEFAULT_MAX_RENDER_POINTS,
                 max_store_bytes: int | None = None) -> None:
        self.store = JobStore(store_dir)
        self.limits = limits
        self.max_active = max_active
        self.max_store_bytes = max_store_bytes
        self.max_render_points = max_render_points
        self.runner = JobRunner(self.store, lambda: make_executor(dask, workers),
                                point_wall_s=limits.max_point_wall_s)
        self.renders = RenderPool(render_workers, render_timeout_s, max_queued_renders)
        self.tables = TableCache()

    def resume(self) -> int:
        """Carry on with the jobs a previous process left unfinished (and hold the store
        to its size, which may have been lowered since)."""
        self.prune()
        n = len(self.store.active())
        if n:
            self.runner.wake()
        return n

    # -- jobs -------------------------------------------------------------------------
    def submit(self, req: RunJobRequest | SweepRequest, key: str | None = None,
               owner: str | None = None) -> tuple[dict[str, Any], bool]:
        """Validate and queue a job; returns ``(job, created)``.

        Raises BeacError (422) for a bad request, :class:`JobsBusy` (429) at the cap
        of unfinished jobs, :class:`IdempotencyConflict` (409) for ``key`` reused by
        ``owner`` with another request (keys are per owner).
        """
        known = key is not None and self.store.has_key(key, owner)
        # at the cap, refused before the request is validated (which compiles the patch
        # and builds its parameters): a flood of submissions costs a count each
        self._check_room(known)
        v = validate_run(req, self.limits) if isinstance(req, RunJobRequest) \
            else validate_sweep(req, self.limits)
        self._check_room(known)
        if not known:
            self.prune()
        # explicit points are stored once, as the job's rows (with their params), not again
        # in its request: a request is read whenever the job is (each dispatch, each poll)
        body = {**{k: x for k, x in v.request.items() if k != "points"},
                "until_computer_s": v.until}
        try:
            job, created = self.store.create(v.kind, body, v.hash, v.points, key, owner)
        except KeyError:
            raise IdempotencyConflict(f"Idempotency-Key {key!r} was used for a different "
                                      "request; use a new key", field="Idempotency-Key") from None
        if created:
            self.runner.wake()
        return job, created

    def prune(self) -> list[str]:
        """Remove the oldest finished jobs while the store holds more than
        ``max_store_bytes`` (nothing without a cap); returns their ids."""
        if self.max_store_bytes is None:
            return []
        gone = self.store.prune(self.max_store_bytes)
        if gone:
            log.info("the job store passed %d bytes: removed %d finished job(s), the oldest",
                     self.max_store_bytes, len(gone))
        return gone

    def _check_room(self, known: bool) -> None:
        if not known and self.store.count_active() >= self.max_active:
            raise JobsBusy(f"{self.max_active} jobs are already queued or running (the cap): "
                           "wait for one to finish or cancel one", field="jobs")

    def get(self, jid: str, owner: str | None = None, kind: str | None = None
            ) -> dict[str, Any] | None:
        """The job, or None if there is none (of ``kind``) that ``owner`` may see."""
        job = self.store.get(jid, owner)
        return None if job is None or (kind is not None and job["kind"] != kind) else job

    def list(self, kind: str | None = None, limit: int = 100, owner: str | None = None
             ) -> list[dict[str, Any]]:
        """The latest jobs ``owner`` may see, newest first."""
        return self.store.list(kind, limit, owner)

    def points(self, jid: str, owner: str | None = None) -> list[dict[str, Any]] | None:
        """The job's points, or None if there is no such job ``owner`` may see (one
        removed meanwhile, to make room, included)."""
        return self.store.points_of(jid, owner)

    def cancel(self, jid: str, owner: str | None = None, kind: str | None = None
               ) -> dict[str, Any] | None:
        """Cancel a job and stop its running points; returns the job as it is now, or None
        if there is none ``owner`` may see.

        A finished job is left as it is.  A point running when the job is cancelled stops
        within about half a second and its result is not stored: the table stays as it
        was at the cancel.
        """
        if self.get(jid, owner, kind) is None:
            return None
        if self.store.cancel(jid, owner):
            self.runner.cancel(jid)
        return self.store.get(jid, owner)

    async def wait(self, jid: str, timeout: float, owner: str | None = None,
                   kind: str | None = None) -> dict[str, Any] | None:
        """The job once finished, or as it is after ``timeout`` seconds (a long poll that
        holds no thread: it sleeps on the event loop between looks at the store)."""
        end = time.monotonic() + timeout
        pause = 0.05
        while True:
            job = self.get(jid, owner, kind)
            if job is None or job["status"] in FINAL or time.monotonic() >= end:
                return job
            await asyncio.sleep(min(pause, max(0.0, end - time.monotonic())))
            pause = min(pause * 1.5, 0.5)

    # -- reports and figures, made in the render workers -------------------------------
    def _done_run(self, jid: str, owner: str | None) -> dict[str, Any]:
        job = self.get(jid, owner, "run")
        if job is None:
            raise JobNotFound(f"no run {shown(jid, 40)}")
        if job["status"] != "done":
            raise JobNotDone(f"run '{jid}' is {job['status']}"
                             + (f": {job['error']}" if job["error"] else ""))
        return job

    async def run_report(self, jid: str, fmt: Literal["html", "pdf"],
                         owner: str | None = None) -> Rendered:
        """The run's report as HTML or PDF, made in a render worker.

        Raises :class:`JobNotFound` (404), :class:`JobNotDone` (409),
        RendererUnavailable (503; PDF needs Chromium), and from the pool RenderTimeout
        (504), RendersBusy (503) or RenderFailed (500).
        """
        job = self._done_run(jid, owner)
        return await self.renders.call(work_run_report, jid, job["request"], fmt,
                                       filename=f"report-{jid}.{fmt}",
                                       what=f"the report of run '{jid}'")

    async def run_plot(self, jid: str, name: str, fmt: Literal["png", "svg", "pdf"],
                       owner: str | None = None) -> Rendered:
        """A named figure of a run (``recorder`` or ``Y-X``), made in a render worker.

        Raises as :meth:`run_report`, and FigureNotFound (404) naming the figures there are.
        """
        job = self._done_run(jid, owner)
        return await self.renders.call(work_run_plot, jid, job["request"], name, fmt,
                                       filename=f"{jid}-{name}.{fmt}",
                                       what=f"figure '{name}' of run '{jid}'")

    async def sweep_map(self, jid: str, metric: str, fmt: Literal["png", "svg", "pdf"],
                        owner: str | None = None) -> Rendered:
        """The sweep's map of ``metric`` (``state`` by default), made in a render worker.

        Raises :class:`JobNotFound` (404), FigureNotFound (404: no such metric),
        RendererUnavailable (503), RenderTimeout (504), RendersBusy (503), RenderFailed.
        """
        job = self.get(jid, owner, "sweep")
        if job is None:
            raise JobNotFound(f"no sweep {shown(jid, 40)}")
        pts = await asyncio.to_thread(self.store.points_of, jid, owner)  # 20,000 rows: a while
        if pts is None:                                     # removed meanwhile
            raise JobNotFound(f"no sweep {shown(jid, 40)}")
        return await self.renders.call(work_sweep_map, job, pts, metric, fmt,
                                       filename=f"sweep-{jid}-map.{fmt}",
                                       what=f"the map of sweep '{jid}'")

    async def render_figure(self, body: dict[str, Any], fmt: Literal["png", "svg", "pdf"]
                            ) -> Rendered:
        """Posted traces (a ``FigureBody`` as a dict) as a plotter or recorder sheet.

        Raises BeacError (422: too many numbers, lengths that disagree, a bad per_volt),
        RendererUnavailable (503), RenderTimeout (504), RendersBusy (503), RenderFailed.
        """
        check_figure_body(body, self.max_render_points)
        kind = body.get("kind", "figure")
        return await self.renders.call(work_render_figure, body, fmt, filename=f"{kind}.{fmt}",
                                       what=f"the {kind} figure")

    async def scale(self, patch_id: str, assignments: dict[str, Any], until: float,
                    headroom_v: float) -> dict[str, Any]:
        """``beac scale``'s choice and worksheet (:func:`beac.analysis.autoscale.choose`),
        made in a render worker under the same timeout and queue as a report."""
        import json
        r = await self.renders.call(work_scale, patch_id, assignments, until, headroom_v,
                                    filename="scale.json", what=f"the scaling of '{patch_id}'")
        out: dict[str, Any] = json.loads(r.data)
        return out

    def close(self) -> None:
        self.runner.stop()
        self.renders.close()
        self.store.close()

