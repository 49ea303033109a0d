"""What a worker does: run a batch of points of one patch.

This module is all a worker process (local pool or Dask) needs: a task is a
plain dict (picklable, small), the result a list of ``(idx, status, result)``.
A worker keeps the patches it has compiled, so the points of a sweep share one
compiled network and only their parameter vectors differ; each point is then
integrated exactly as ``beac run`` would (same solver, same options, same
event location), so a sweep's table equals the same points run one by one.
"""

from __future__ import annotations

import gc
import hashlib
import logging
import math
import sqlite3
import time
import traceback
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..engine import codegen
from ..engine.compile import Network, compile_patch, parse_assignments
from ..engine.errors import BeacError, SettingError
from ..engine.integrate import MAX_SAMPLES, Chunk, EventLog, Lanes, output_bytes
from ..engine.machine import Machine, options_for
from ..engine.patch import Patch, load_runnable, loads_patch

log = logging.getLogger("beac.jobs")


def patch_key(patch_id: str | None, patch_text: str | None) -> str:
    if patch_text is not None:
        return "text:" + hashlib.sha256(patch_text.encode()).hexdigest()
    return f"id:{patch_id}"


COMPILED = 32
"""Patches (by library id, or by inline text) kept compiled: more than the library's
runnable patches, so that a console switching between them never loads one again."""


@lru_cache(maxsize=COMPILED)
def _compiled(key: str, patch_id: str | None, patch_text: str | None) -> tuple[Patch, Network]:
    del key  # the cache key; the text itself may be long
    patch = (loads_patch(patch_text, source="<inline patch>", patch_id="inline")
             if patch_text is not None else load_runnable(str(patch_id)))
    return patch, compile_patch(patch)


def compiled(patch_id: str | None, patch_text: str | None) -> tuple[Patch, Network]:
    """A patch (a library id, or an inline text) and its network, compiled once and kept:
    a sweep's points, a new session and a session's patch change share them.  An id that
    is not a string is refused as :func:`load_runnable` refuses it (naming the field)."""
    if patch_text is None and not isinstance(patch_id, str):
        load_runnable(patch_id)  # type: ignore[arg-type]
    return _compiled(patch_key(patch_id, patch_text), patch_id, patch_text)


def events_only(patch: Patch) -> bool:
    """True when every metric of the patch reads events only (samples are not needed)."""
    return bool(patch.metrics) and all(m.get("kind") in ("free_piston", "events")
                                       for m in patch.metrics.values())


def metric_elements(patch: Patch) -> frozenset[str] | None:
    """The elements whose events the patch's metrics read (None: keep every event).

    Free-piston metrics read the velocity relay driver's reversals (and overloads,
    which are always kept); other metric kinds may read anything.
    """
    specs = list(patch.metrics.values())
    if specs and all(s.get("kind") == "free_piston" for s in specs):
        return frozenset(str(s.get("velocity_driver", "Av")) for s in specs)
    return None


DEFAULT_POINT_WALL_S = 120.0
"""Wall-clock seconds one point may take before it is stopped (Limits.max_point_wall_s)."""
SLICE_WALL_S = 0.1
"""Wall time one slice of computer time aims at: the checks between slices come this often."""
CANCEL_POLL_S = 0.25
"""How often (wall seconds) a running point asks whether its job was cancelled."""


class PointTimeout(BeacError):
    """A point ran longer than its wall-clock limit."""


class PointCancelled(Exception):
    """The point's job was cancelled while it ran (its result is not wanted)."""


class CancelCheck:
    """Asks, at most every ``CANCEL_POLL_S`` of wall time, whether a job was cancelled.

    ``source`` says where the answer lives: ``{"sqlite": PATH, "job": ID}`` for the
    local pool (the worker reads the job's status from the store, read-only) or
    ``{"dask_event": NAME}`` for a Dask cluster (an Event the service sets on cancel,
    since Dask workers may not share the server's filesystem).

    The first question waits ``CANCEL_POLL_S`` too: a batch begins just after it was
    handed out, when the runner has already dropped the batches of a cancelled job that
    had not started, so asking then would cost a round trip (to the Dask scheduler, for
    a cluster) and rarely find a cancel.
    """

    def __init__(self, source: dict[str, Any] | None) -> None:
        self.source = source or {}
        self._next = time.monotonic() + CANCEL_POLL_S
        self._event: Any = None

    def __call__(self) -> bool:
        if not self.source:
            return False
        now = time.monotonic()
        if now < self._next:
            return False
        self._next = now + CANCEL_POLL_S
        try:
            if "sqlite" in self.source:
                return _job_status(self.source["sqlite"], self.source["job"]) == "cancelled"
            if "dask_event" in self.source:
                if self._event is None:
                    from distributed import Event

                    self._event = Event(self.source["dask_event"])
                return bool(self._event.is_set())
        except Exception:  # a store or scheduler that cannot answer: keep running
            return False
        return False


class _Count:
    """A hand-back count kept in the worker's own memory (a Dask worker's: its executor
    raises it with ``Client.run``)."""

    value = 0


_hand_backs: Any = _Count()
"""How often this worker's executor has asked its running tasks to hand back the points
they have not begun (:func:`hand_back_count`): the local pool's shared counter, set by
:func:`use_hand_back_count` as a worker starts, or a :class:`_Count`."""


def use_hand_back_count(count: Any) -> None:
    """In a worker, as it starts: read hand-backs from ``count`` (anything with an int
    ``value``: the local pool's shared counter)."""
    global _hand_backs
    _hand_backs = count


def hand_back_now() -> None:
    """In a Dask worker (``Client.run``): a hand-back is asked.  The count is raised, not
    set, since several services (each with its own client) may share the workers."""
    _hand_backs.value += 1


def hand_back_count() -> int:
    """How often this worker has been asked to hand back its tasks' points not begun (see
    :func:`run_batch`)."""
    return int(_hand_backs.value)


_readers: dict[str, sqlite3.Connection] = {}


def _job_status(path: str, jid: str) -> str | None:
    """The job's status read from the store (one read-only connection per worker)."""
    db = _readers.get(path)
    if db is None:
        db = sqlite3.connect(f"{Path(path).resolve().as_uri()}?mode=ro", uri=True,
                             timeout=1.0, check_same_thread=False)
        _readers[path] = db
    # fetchall ends the read at once: an open read would hold back the WAL's checkpoints
    rows = db.execute("SELECT status FROM jobs WHERE id = ?", (jid,)).fetchall()
    return str(rows[0][0]) if rows else None


def _join(chunks: list[Chunk], n_signals: int) -> Chunk:
    """The slices of one run as the single chunk ``run_until`` would have returned."""
    if len(chunks) == 1:
        return chunks[0]
    last = chunks[-1]
    times = [c.times for c in chunks if c.times.size]
    values = [c.values for c in chunks if c.values.size]
    return Chunk(chunks[0].t0, last.t1,
                 np.concatenate(times) if times else np.empty(0),
                 np.concatenate(values) if values else np.empty((0, n_signals)),
                 EventLog.join([c.events for c in chunks]), last.state, last.status, last.message)


PROBE = 1 / 64
"""The first slice, as a fraction of the point's computer time."""
FIRST_SLICE = 1 / 2
"""The share of ``slice_wall_s`` a first slice sized from a known rate aims at: a lane
group of a sweep's points then runs in one kernel call (each call more costs its lanes
about 60 us each of Python), and a rate eight times too low still checks the clock
within a few tenths of a second."""


def _check_samples(m: Machine, until: float) -> None:
    """The cap one ``run_until`` call has on samples: slices must not lift it."""
    dt = m.options.sample_dt
    if (until - m.t) / dt + 2 > MAX_SAMPLES:
        raise SettingError(f"{int((until - m.t) / dt) + 2} samples at sample_dt={dt:g} s is "
                           f"more than {MAX_SAMPLES}: raise sample_dt or shorten the run",
                           field="sample_dt")


def _sliced(run_to: Callable[[float], bool], t0: float, until: float, *,
            wall_s: float | None, cancelled: Callable[[], bool] | None,
            slice_wall_s: float, t_start: float, rate: float | None) -> bool:
    """Call ``run_to(t)`` for growing computer times ``t`` up to ``until``, checking the
    clock between the calls (see :func:`advance_bounded`); ``run_to`` returns whether
    the run goes on (false: it halted).  Returns false when the wall time since
    ``t_start`` passed ``wall_s`` before the run was over, true otherwise; raises
    :class:`PointCancelled` when ``cancelled()`` says so."""
    span = until - t0
    step = span * PROBE if span > 0 else 0.0
    if step > 0 and rate is not None and rate > 0:
        step = max(step, slice_wall_s * FIRST_SLICE / rate)
    t = t0
    while True:
        t_next = until if step <= 0 or t + step >= until else t + step
        ts = time.perf_counter()
        going = run_to(t_next)
        t = t_next
        now = time.perf_counter()
        if not going or t >= until:
            return True
        if wall_s is not None and now - t_start > wall_s:
            return False
        if cancelled is not None and cancelled():
            raise PointCancelled
        cost = now - ts
        # the next slice aims at slice_wall_s, growing at most 8x at a time
        step = step * 8 if cost <= slice_wall_s / 8 else step * max(0.1, slice_wall_s / cost)


def advance_bounded(m: Machine, until: float, *, wall_s: float | None = None,
                    cancelled: Callable[[], bool] | None = None,
                    slice_wall_s: float = SLICE_WALL_S,
                    started: float | None = None,
                    rate: float | None = None) -> tuple[Machine, Chunk]:
    """``m.run_until(until)`` in slices of computer time, checking the clock between them.

    The engine gives the same steps, events and samples whatever the slices (tested
    bit for bit in tests/engine/test_chunks_and_modes.py), so a sliced point equals
    ``beac run``.  The first slice (``PROBE`` of the run) measures the wall time per
    computer second; each next slice is sized to cost about ``slice_wall_s``.  Raises
    :class:`PointTimeout` past ``wall_s`` and :class:`PointCancelled` when
    ``cancelled()`` says so.  ``started`` (a ``time.perf_counter()`` reading) is when the
    point began, for a point made of several runs (``--autoscale``); by default, now.
    ``rate`` is the wall time per computer second a like run took (a sweep's previous
    point): the first slice is then sized from it, to cost about ``FIRST_SLICE`` of
    ``slice_wall_s`` at that rate, rather than probed.  Returns the machine that ran and
    its whole chunk.
    """
    t_start = time.perf_counter() if started is None else started
    _check_samples(m, until)
    chunks: list[Chunk] = []

    def run_to(t: float) -> bool:
        chunks.append(m.run_until(t))
        return chunks[-1].status == "ok"

    if not _sliced(run_to, m.t, until, wall_s=wall_s, cancelled=cancelled,
                   slice_wall_s=slice_wall_s, t_start=t_start, rate=rate):
        raise PointTimeout(f"the point took more than {wall_s:g} s of wall time (it "
                           f"reached {m.t:g} of {until:g} s of computer time): shorten "
                           "'until' or loosen rtol", field="until")
    return m, _join(chunks, m.net.n_signals)


def _sample_dt(patch: Patch, until: float, sample_dt: float | None, arrays: bool,
               default: float) -> float:
    """A point's sample interval: as asked, else one sample for a point whose metrics read
    events only (and whose traces are not kept), else the patch's ``default``."""
    if sample_dt is not None:
        return sample_dt
    return until if not arrays and events_only(patch) else default


def _machine(patch: Patch, net: Network, assignments: dict[str, Any], until: float, *,
             sample_dt: float | None, arrays: bool, rtol: float | None) -> Machine:
    """The machine of one point, as ``beac run`` builds it (a point whose metrics read
    events only takes one sample)."""
    settings = parse_assignments(assignments, net)
    opts = options_for(patch, rtol=rtol, atol=rtol)
    opts.sample_dt = _sample_dt(patch, until, sample_dt, arrays, opts.sample_dt)
    opts.validate()
    m = Machine(patch, settings, opts, network=net)
    if not arrays:
        m.sim.event_elements = metric_elements(patch)
    return m


def _result(m: Machine, chunk: Chunk, until: float, *, arrays: bool,
            seconds: float) -> dict[str, Any]:
    """A point's result: its status, metrics and state (and with ``arrays``, its traces).

    Its ``seconds`` are the wall seconds of its run, ``seconds``, and of this (its metrics
    are about a tenth of a pescara point's time, and the job runner sizes tasks from it).
    """
    from ..analysis.runs import RunResult

    t0 = time.perf_counter()
    res = RunResult(m, chunk, until)
    out: dict[str, Any] = {"status": chunk.status, "message": chunk.message,
                           "metrics": res.metrics(),
                           "steps": m.sim.stats.get("steps"),
                           "seconds": seconds}
    fp = out["metrics"]
    out["state"] = fp.get("state") if isinstance(fp, dict) and "state" in fp else (
        "ok" if chunk.status == "ok" else "halted")
    if arrays:
        out["run"] = res.to_json()
        out["arrays"] = {"t_computer": res.times,
                         **{name: res.channel(name) for name in m.channels}}
        out["units"] = {name: c.unit for name, c in m.channels.items()}
    out["seconds"] = seconds + (time.perf_counter() - t0)
    return out


def run_point(patch: Patch, net: Network, assignments: dict[str, Any], until: float,
              *, sample_dt: float | None = None, arrays: bool = False,
              rtol: float | None = None, wall_s: float | None = DEFAULT_POINT_WALL_S,
              cancelled: Callable[[], bool] | None = None,
              slice_wall_s: float = SLICE_WALL_S,
              started: float | None = None, rate: float | None = None) -> dict[str, Any]:
    """One point, as ``beac run`` computes it, stopped past ``wall_s`` (counted from
    ``started``, by default now) or on cancel; ``rate`` as in :func:`advance_bounded`."""
    t0 = time.perf_counter()
    m = _machine(patch, net, assignments, until, sample_dt=sample_dt, arrays=arrays, rtol=rtol)
    m, chunk = advance_bounded(m, until, wall_s=wall_s, cancelled=cancelled,
                               slice_wall_s=slice_wall_s, started=started, rate=rate)
    return _result(m, chunk, until, arrays=arrays, seconds=time.perf_counter() - t0)


LANES = 8
"""Points of a batch run together, as the lanes of one kernel call (:func:`run_lanes`)."""
LANES_BYTES = 64 << 20
"""The most the lanes' output buffers (samples and events) of one kernel call may take;
a point whose buffers alone take more runs in a group of one."""


def lanes_for(net: Network, until: float, sample_dt: float) -> int:
    """How many points of ``net`` run to ``until`` at ``sample_dt`` go in one lane group."""
    per_lane = output_bytes(net, int(until / sample_dt) + 2)
    return max(1, min(LANES, LANES_BYTES // per_lane))


def run_lanes(patch: Patch, net: Network, assignments: list[dict[str, Any]], until: float,
              *, sample_dt: float | None = None, arrays: bool = False,
              rtol: float | None = None, wall_s: float | None = DEFAULT_POINT_WALL_S,
              cancelled: Callable[[], bool] | None = None,
              slice_wall_s: float = SLICE_WALL_S,
              rate: float | None = None) -> list[dict[str, Any] | BeacError]:
    """Several points, each as :func:`run_point` computes it, run as the lanes of one
    kernel call (:class:`~beac.engine.integrate.Lanes`): each point's result is the one
    it has run alone, bit for bit (tests/engine/test_lanes.py).  A point whose settings
    are refused gets its error in its place.

    The lanes run in slices, as a single point does, and share the clock: should they
    pass ``wall_s`` together, each point not yet done goes on alone, under its own
    ``wall_s`` from then, so that no point is stopped for the time it shared.  Each
    point's ``seconds`` is its share of the group's wall time.  ``rate`` is a point's
    wall time per computer second, as for :func:`run_point`."""
    t_start = time.perf_counter()
    out: list[Any] = [None] * len(assignments)       # each point's result or error
    machines: list[tuple[int, Machine]] = []
    for i, a in enumerate(assignments):
        try:
            m = _machine(patch, net, a, until, sample_dt=sample_dt, arrays=arrays, rtol=rtol)
            _check_samples(m, until)
            machines.append((i, m))
        except BeacError as exc:
            out[i] = exc
    if not machines:
        return out
    lanes = Lanes([m.sim for _, m in machines])
    chunks: list[list[Chunk]] = [[] for _ in machines]

    def run_to(t: float) -> bool:
        for k, ch in enumerate(lanes.advance(t)):
            if ch is not None:
                chunks[k].append(ch)
        return any(not m.sim.halted for _, m in machines)

    together = _sliced(run_to, 0.0, until, wall_s=wall_s, cancelled=cancelled,
                       slice_wall_s=slice_wall_s, t_start=t_start,
                       rate=None if rate is None else rate * len(machines))
    share = (time.perf_counter() - t_start) / len(machines)
    for k, (i, m) in enumerate(machines):
        seconds = share
        if not together and not m.sim.halted and m.t < until:
            t_alone = time.perf_counter()
            try:
                _, rest = advance_bounded(m, until, wall_s=wall_s, cancelled=cancelled,
                                          slice_wall_s=slice_wall_s, rate=rate)
            except PointTimeout as exc:
                out[i] = exc
                continue
            chunks[k].append(rest)
            seconds += time.perf_counter() - t_alone
        out[i] = _result(m, _join(chunks[k], net.n_signals), until, arrays=arrays,
                         seconds=seconds)
    return out


def _generated_chosen() -> bool:
    """Whether ``$BEAC_KERNEL`` asks for the generated kernel (a bad value: no, and each
    point reports it)."""
    try:
        return codegen.kernel_choice() == "generated"
    except ValueError:
        return False


def kernel_ready(net: Network) -> None:
    """With the generated kernel chosen (``BEAC_KERNEL``) and compiled on disk, load the
    best tier of it there now, before a batch's first point.  Otherwise the points would
    run on the interpreter while it loads in the background, and the load and the points
    would share the worker's core.  A kernel not yet compiled is left to the background,
    as for a session; a load that fails leaves the points on the kernel they have."""
    if not _generated_chosen():
        return
    have = codegen.loaded(net)
    if have is not None and codegen.tier_of(have) >= codegen.FULL:
        return      # the best there is: no need to look on disk (2 ms a batch)
    tier = next((t for t in (codegen.FULL, codegen.QUICK) if codegen.on_disk(net, t)), None)
    if tier is None or (have is not None and codegen.tier_of(have) >= tier):
        return
    try:
        codegen.load(net, tier)
    except Exception:  # the points run as they would have without it
        log.warning("loading the generated kernel of '%s' failed", net.patch.id,
                    exc_info=True)


def _group_size(size: int, budget: float | None, rate: float | None, until: float) -> int:
    """The points of a batch's next lane group: ``size``, unless the batch has a budget,
    which is checked between groups: then a first group of one point measures the cost
    of a point, and each next group is at most a quarter of the budget at that cost."""
    if budget is None:
        return size
    if rate is None:
        return 1
    return max(1, min(size, int(budget / 4 / max(rate * until, 1e-9))))


def _failure(exc: BaseException) -> dict[str, Any]:
    """A failed point's result: what to fix, for bad input; with the trace, for a bug."""
    if isinstance(exc, BeacError):
        return {"error": str(exc), "state": "error"}
    return {"error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc(limit=5),
            "state": "error"}


def run_batch(task: dict[str, Any]) -> list[tuple[int, str, dict[str, Any]]]:
    """Run the points of ``task``; a failing point is reported, not raised.

    The points run in groups of up to :data:`LANES`, each group as the lanes of one
    kernel call (:func:`run_lanes`; with a budget, see :func:`_group_size`).  A point
    past the task's ``wall_s`` is stored as failed with what to change; once the job is
    cancelled the batch stops and returns what it has (the store drops it).  Past the
    task's ``budget_s`` of wall time (counted from its start, checked between groups)
    the batch returns the points it has finished: the others are still pending in the
    store, and the runner hands them out again.  So it does when its executor has asked
    the running tasks to hand back what they have not begun (:func:`hand_back_count`
    changed since the task began, or since it last looked: a worker idles at a sweep's
    end), if those points would take at least the task's ``hand_back_s`` at the last
    group's pace.
    """
    patch, net = compiled(task.get("patch"), task.get("patch_text"))
    kernel_ready(net)
    fixed = dict(task.get("settings") or {})
    wall_s = task.get("wall_s", DEFAULT_POINT_WALL_S)
    cancelled = CancelCheck(task.get("cancel"))
    out: list[tuple[int, str, dict[str, Any]]] = []
    until = float(task["until"])
    arrays = bool(task.get("arrays"))
    dt = _sample_dt(patch, until, task.get("sample_dt"), arrays, options_for(patch).sample_dt)
    size = lanes_for(net, until, dt) if until > 0 else 1
    rate = None        # wall seconds per computer second of a point, from the last group
    budget = task.get("budget_s")
    begun = time.perf_counter()
    asked = hand_back_count()
    todo = list(task["points"])
    g = 0
    while g < len(todo):
        if cancelled() or (budget is not None and out
                           and time.perf_counter() - begun > budget):
            break
        if out and hand_back_count() != asked:
            asked = hand_back_count()
            # the points not begun are worth handing back if they take longer than
            # the task's least (a few of its executor's costs per task)
            if (rate is not None and rate * until * (len(todo) - g)
                    >= task.get("hand_back_s", math.inf)):
                break
        group = todo[g:g + _group_size(size, budget, rate, until)]
        g += len(group)
        started = time.perf_counter()
        try:
            results = run_lanes(patch, net, [{**fixed, **params} for _, params in group],
                                until, sample_dt=task.get("sample_dt"), arrays=arrays,
                                rtol=task.get("rtol"), wall_s=wall_s, cancelled=cancelled,
                                rate=rate)
        except PointCancelled:
            break
        except Exception as exc:
            out += [(idx, "failed", _failure(exc)) for idx, _ in group]
            continue
        if until > 0:
            rate = (time.perf_counter() - started) / until / len(group)
        for (idx, params), res in zip(group, results, strict=True):
            if isinstance(res, BeacError):
                out.append((idx, "failed", _failure(res)))
                continue
            if task.get("autoscale"):
                try:
                    res = _autoscaled(patch, net, {**fixed, **params}, res, task,
                                      wall_s=wall_s, cancelled=cancelled,
                                      started=time.perf_counter() - res["seconds"])
                except PointCancelled:
                    return out
                except Exception as exc:
                    out.append((idx, "failed", _failure(exc)))
                    continue
            out.append((idx, "done", res))
    return out


def _autoscaled(patch: Patch, net: Network, assignments: dict[str, Any], res: dict[str, Any],
                task: dict[str, Any], *, wall_s: float | None,
                cancelled: Callable[[], bool], started: float) -> dict[str, Any]:
    """``--autoscale``: a point that overloaded, rescaled (beac scale) and run again.

    The measuring runs and the rerun count against the point's own wall-clock limit and
    stop on cancel, like its first run: the point as a whole gets ``wall_s``."""
    from ..analysis.autoscale import rescale_point
    until = float(task["until"])

    def again(a: dict[str, Any]) -> dict[str, Any]:
        return run_point(patch, net, a, until, sample_dt=task.get("sample_dt"),
                         arrays=bool(task.get("arrays")), rtol=task.get("rtol"),
                         wall_s=wall_s, cancelled=cancelled, started=started)

    def advance(m: Machine, t: float) -> tuple[Machine, Chunk]:
        return advance_bounded(m, t, wall_s=wall_s, cancelled=cancelled, started=started)
    return rescale_point(patch, net, assignments, until, res, again, rtol=task.get("rtol"),
                         advance=advance)


PRELOAD = 2
"""Generated kernels a worker loads when it starts (the most recently used ones)."""
WARM_RUN_S = 1e-3
"""Computer seconds of the short run that warms a preloaded kernel's patch."""


_frozen = False


def _freeze_once() -> None:
    """Collect, then freeze what a warmed worker holds (its modules, numba's dispatchers,
    pint's registry: about 160,000 objects), once per process: the collector then passes
    over them.  Without it, a fresh pool worker's first full collection came in its first
    sweep's tasks and took 113 ms (in tasks of 194 and 319 ms, pescara's points), and the
    first task of each of two fresh workers ran at 2.6-6.4 ms a point (1.8-2.9 ms with
    it, 1.4-2.5 ms for the tasks after)."""
    global _frozen
    if not _frozen:
        gc.collect()
        gc.freeze()
        _frozen = True


def warm() -> None:
    """Load the compiled kernel in a fresh worker (numba's cache; its lanes entry, which
    a worker's points run on) before the first task; with the generated kernel chosen,
    also the :data:`PRELOAD` generated kernels used last
    (:func:`beac.engine.codegen.preload`), each with its patch compiled and run for
    :data:`WARM_RUN_S` (its first parameter vector, checked with units, is the slow one),
    so that a new service's first sweep of a patch run lately does none of this in every
    worker.  Then the worker's objects are frozen out of the collector's way
    (:func:`_freeze_once`)."""
    try:
        _warm()
    finally:
        _freeze_once()


def _warm() -> None:
    patch, net = compiled("fig06_mass_spring", None)
    run_lanes(patch, net, [{}], 0.1)        # a worker runs its points as lanes
    if not _generated_chosen():
        return
    try:
        names = codegen.preload(PRELOAD)
    except OSError:  # no cache directory: nothing to preload
        log.warning("no kernel cache to preload from", exc_info=True)
        return
    for name in names:
        pid = codegen.patch_of(name)
        if pid is None or pid == "inline":
            continue                    # an inline patch's text is not kept
        try:
            patch, net = compiled(pid, None)
            if codegen.module_name(net) == name:
                run_lanes(patch, net, [{}], WARM_RUN_S)
        except Exception:   # a patch since removed or changed: warming never stops a worker
            log.info("warming the patch '%s' of kernel %s failed", pid, name, exc_info=True)

