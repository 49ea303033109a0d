"""Reports and figures, made in a small pool of worker processes.

A report or a figure of a run draws on the run computed again (a run is
deterministic; the store keeps its traces, not its machine), which can take
tens of seconds and a hundred megabytes; a figure goes through a headless
Chromium.  Neither belongs in the server process: this pool (one ``spawn``
worker by default, since Chromium is heavy) does them, keeps its Chromium
started between requests, and keeps the last runs it recomputed in a cache
bounded by count and by bytes.  Every call has a wall-clock timeout; a worker
past it is killed and a fresh pool started.

Workers answer with plain tuples (not exceptions, which do not all survive
pickling): ``("ok", data, media_type)`` or ``("error", kind, message, field)``,
and :class:`RenderPool` raises the matching exception in the server.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import multiprocessing as mp
import os
import threading
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..engine.errors import BeacError
from ..report.render import MEDIA_TYPES, RendererUnavailable

DEFAULT_RENDER_WORKERS = 1
DEFAULT_RENDER_TIMEOUT_S = 120.0
DEFAULT_MAX_QUEUED_RENDERS = 8
RUN_CACHE_RUNS = 4
"""Recomputed runs a render worker keeps (for the next figure of the same run)."""
RUN_CACHE_BYTES = 400 << 20
"""...and the bytes of traces they may hold together (the newest is always kept)."""


@dataclass(frozen=True)
class Rendered:
    """What a report or figure request returns: the bytes and how to serve them."""

    data: bytes
    media_type: str
    filename: str


class Refused(Exception):
    """A request the job service turns down, with the sentence a client is shown."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message

    def __str__(self) -> str:
        return self.message


class FigureNotFound(Refused, LookupError):
    """No such figure of this run, or no such metric in this sweep (a 404)."""


class RenderTimeout(Exception):
    """The render took longer than its wall-clock limit; its worker was stopped."""


class RendersBusy(Exception):
    """Too many reports and figures are waiting already: try again shortly."""


class RenderFailed(Exception):
    """The render worker failed for a reason that is not the request's (a bug)."""


MADE_CACHE_BYTES = 64 << 20
"""Bytes of finished reports and figures a render worker keeps: a done run never changes,
and building its report (figures, Appendix V, the digital reference) is the slow part."""

# -- in the worker ---------------------------------------------------------------------

_runs: OrderedDict[str, Any] = OrderedDict()
_made: OrderedDict[tuple[str, ...], tuple[bytes, str]] = OrderedDict()


def _cached(key: tuple[str, ...], make: Callable[[], tuple[bytes, str]]
            ) -> Callable[[], tuple[bytes, str]]:
    """``make``, answered from the worker's bounded cache of what it made before."""
    def get() -> tuple[bytes, str]:
        if key in _made:
            _made.move_to_end(key)
            return _made[key]
        out = make()
        _made[key] = out
        while _made and sum(len(d) for d, _ in _made.values()) > MADE_CACHE_BYTES:
            _made.popitem(last=False)
        return out
    return get


def _run_bytes(res: Any) -> int:
    ch = res.chunk
    return int(ch.values.nbytes + ch.times.nbytes
               + sum(e.signals.nbytes for e in ch.events if e.signals is not None))


def _run_result(jid: str, request: dict[str, Any]) -> Any:
    """The run of job ``jid`` computed again, from the worker's bounded cache."""
    from ..analysis.runs import run_patch
    from ..engine.patch import loads_patch

    if jid in _runs:
        _runs.move_to_end(jid)
        return _runs[jid]
    patch = loads_patch(request["patch_text"], source="<inline patch>", patch_id="inline") \
        if request.get("patch_text") else request["patch"]
    res = run_patch(patch, dict(request.get("settings", {})),
                    until=request["until_computer_s"], sample_dt=request.get("sample_dt"),
                    rtol=request.get("rtol"))
    _runs[jid] = res
    while len(_runs) > 1 and (len(_runs) > RUN_CACHE_RUNS
                              or sum(_run_bytes(r) for r in _runs.values()) > RUN_CACHE_BYTES):
        _runs.popitem(last=False)
    return res


def _figure_bytes(fig: Any, fmt: str) -> bytes:
    from ..report.render import renderer

    return renderer().figure(fig, fmt)


def _answer(make: Callable[[], tuple[bytes, str]]) -> tuple[Any, ...]:
    try:
        data, media = make()
        return ("ok", data, media)
    except RendererUnavailable as exc:
        return ("error", "unavailable", exc.message, exc.field)
    except FigureNotFound as exc:
        return ("error", "not_found", exc.message, None)
    except BeacError as exc:
        return ("error", "bad", exc.message, exc.field)
    except Exception as exc:  # a bug: say what, the server logs it
        return ("error", "failed", f"{type(exc).__name__}: {exc}", None)


def work_scale(patch_id: str, assignments: dict[str, Any], until: float,
               headroom_v: float) -> tuple[Any, ...]:
    """``beac scale`` for the API, as JSON bytes: a dozen runs with ideal amplifiers, in a
    worker like a report (never in the server process)."""
    def make() -> tuple[bytes, str]:
        import json

        from ..analysis import autoscale
        from ..engine.patch import load_runnable

        s = autoscale.choose(load_runnable(patch_id), assignments, until=until,
                             headroom_v=headroom_v)
        out = s.to_json()
        out["worksheet"] = autoscale.worksheet(s)
        return json.dumps(out).encode(), "application/json"
    return _answer(make)


def work_run_report(jid: str, request: dict[str, Any], fmt: str) -> tuple[Any, ...]:
    def make() -> tuple[bytes, str]:
        from ..report import document

        # beside section 16, the settings that reproduce it (beac fit, ~40 short runs,
        # about a second): for a patch of the library, as `beac report` does
        rep = document.build(_run_result(jid, request),
                             fit=bool(request.get("patch")) and not request.get("patch_text"))
        if fmt == "html":
            return document.to_html(rep).encode("utf-8"), MEDIA_TYPES["html"]
        return document.to_pdf(rep), MEDIA_TYPES["pdf"]
    return _answer(_cached(("report", jid, fmt), make))


def work_run_plot(jid: str, request: dict[str, Any], name: str, fmt: str) -> tuple[Any, ...]:
    def make() -> tuple[bytes, str]:
        from ..report.figures import run_figure, run_figure_names

        res = _run_result(jid, request)
        try:
            fig = run_figure(res, name)
        except KeyError:
            raise FigureNotFound(f"no figure '{name}': use one of "
                                 f"{', '.join(run_figure_names(res))}, or Y-X of two "
                                 f"channels ({', '.join(res.machine.channels)})") from None
        return _figure_bytes(fig, fmt), MEDIA_TYPES[fmt]
    return _answer(_cached(("plot", jid, name, fmt), make))


def work_sweep_map(job: dict[str, Any], points: list[dict[str, Any]], metric: str,
                   fmt: str) -> tuple[Any, ...]:
    def make() -> tuple[bytes, str]:
        from . import tables

        try:
            fig = tables.map_figure(job, points, metric)
        except KeyError:
            cols = [c for c in tables.rows(job, points)[0]
                    if c not in ("idx", *tables.swept_names(job, points))]
            raise FigureNotFound(f"no metric '{metric}' in this sweep's table: use one of "
                                 f"{', '.join(cols)}") from None
        return _figure_bytes(fig, fmt), MEDIA_TYPES[fmt]
    return _answer(make)


def _series(s: dict[str, Any]) -> Any:
    from ..report.figures import Series

    name = str(s.get("name", ""))
    per_volt = float(s.get("per_volt", 1.0))
    if not math.isfinite(per_volt) or per_volt == 0:
        raise BeacError("per_volt must be a finite non-zero number", field=f"{name}.per_volt")
    v = np.array([np.nan if x is None else x for x in s.get("volts", [])], dtype=float)
    return Series(name, s.get("label") or name, s.get("unit", ""), abs(per_volt), v)


def figure_from_body(body: dict[str, Any]) -> Any:
    """A plotter (x-y) or recorder figure from posted traces (``FigureBody`` as a dict)."""
    from ..report.figures import time_figure, xy_figure

    title = str(body.get("title", ""))
    if body.get("kind") == "xy":
        return xy_figure(_series(body["x"]), _series(body["y"]), title=title)
    return time_figure(np.array(body["t"], dtype=float),
                       [_series(c) for c in body["channels"]], title=title,
                       marks=list(body.get("marks") or []))


def work_render_figure(body: dict[str, Any], fmt: str) -> tuple[Any, ...]:
    return _answer(lambda: (_figure_bytes(figure_from_body(body), fmt), MEDIA_TYPES[fmt]))


def check_figure_body(body: dict[str, Any], max_points: int) -> None:
    """The cheap checks of a posted figure, before it is sent to a worker: its size
    (every number it carries counts, the times too) and that its lengths agree."""
    series = [*body.get("channels", []), *(body[k] for k in ("x", "y") if body.get(k))]
    n = sum(len(s.get("volts", [])) for s in series) + len(body.get("t") or []) \
        + len(body.get("marks") or [])
    if n > max_points:
        raise BeacError(f"{n} numbers is more than the {max_points} a figure may carry "
                        "(volts, t and marks together)", field="volts")
    if body.get("kind") == "xy":
        x, y = body.get("x"), body.get("y")
        if x is None or y is None or len(x.get("volts", [])) != len(y.get("volts", [])):
            raise BeacError("an x-y figure needs 'x' and 'y' of the same length", field="x")
    else:
        t, chans = body.get("t"), body.get("channels") or []
        if t is None or not chans or any(len(c.get("volts", [])) != len(t) for c in chans):
            raise BeacError("a recorder figure needs 't' and channels of its length",
                            field="channels")


def _init(parent: int) -> None:
    """Import the report's modules in a fresh worker, so the first request is not slower;
    the worker ends with the server (:func:`beac.jobs.executor.exit_with_parent`)."""
    from ..report import document, figures  # noqa: F401
    from .executor import exit_with_parent
    exit_with_parent(parent)


# -- in the server ---------------------------------------------------------------------

class RenderPool:
    """A small pool of render workers, started on first use."""

    def __init__(self, workers: int = DEFAULT_RENDER_WORKERS,
                 timeout_s: float = DEFAULT_RENDER_TIMEOUT_S,
                 max_queued: int = DEFAULT_MAX_QUEUED_RENDERS) -> None:
        self.workers = workers
        self.timeout_s = timeout_s
        self.max_queued = max_queued
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()
        self._waiting = 0

    def _executor(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"),
                                                 initializer=_init,
                                                 initargs=(os.getpid(),))
            return self._pool

    def _kill(self, pool: ProcessPoolExecutor) -> None:
        """Stop a pool whose worker is stuck: its processes are killed, a new pool starts."""
        with self._lock:
            if self._pool is pool:
                self._pool = None
        procs = list(getattr(pool, "_processes", {}).values())
        for p in procs:
            with contextlib.suppress(Exception):      # already gone
                p.kill()
        pool.shutdown(wait=False, cancel_futures=True)

    async def call(self, fn: Callable[..., tuple[Any, ...]], *args: Any, filename: str,
                   what: str) -> Rendered:
        """Run ``fn(*args)`` in a worker and turn its answer into bytes or an exception."""
        with self._lock:
            if self._waiting >= self.max_queued:
                raise RendersBusy(f"{self._waiting} reports and figures are being made "
                                  "already: try again in a few seconds")
            self._waiting += 1
        try:
            pool = self._executor()
            fut = pool.submit(fn, *args)
            try:
                answer = await asyncio.wait_for(asyncio.wrap_future(fut), self.timeout_s)
            except TimeoutError:
                self._kill(pool)
                raise RenderTimeout(f"{what} took more than {self.timeout_s:g} s: it was "
                                    "stopped (a shorter run makes a quicker report)") from None
            except Exception as exc:  # the worker died (BrokenProcessPool)
                self._kill(pool)
                raise RenderFailed(f"the render worker failed making {what}: "
                                   f"{type(exc).__name__}: {exc}") from None
        finally:
            with self._lock:
                self._waiting -= 1
        if answer[0] == "ok":
            return Rendered(answer[1], answer[2], filename)
        _, kind, message, field = answer
        if kind == "unavailable":
            raise RendererUnavailable(message, field=field or "chromium")
        if kind == "not_found":
            raise FigureNotFound(message)
        if kind == "bad":
            raise BeacError(message, field=field)
        raise RenderFailed(message)

    def close(self) -> None:
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)
            for p in list((getattr(pool, "_processes", None) or {}).values()):
                p.terminate()
