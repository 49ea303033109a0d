"""What a worker does: run a batch of points of one patch.

This module is all a worker process (local pool or Dask) needs: a task is a
plain dict (picklable, small), the result a list of ``(idx, status, result)``.
A worker keeps the patches it has compiled, so the points of a sweep share one
compiled network and only their parameter vectors differ; each point is then
integrated exactly as ``beac run`` would (same solver, same options, same
event location), so a sweep's table equals the same points run one by one.
"""

from __future__ import annotations

import hashlib
import time
import traceback
from functools import lru_cache
from typing import Any

from ..engine.compile import Network, compile_patch, parse_assignments
from ..engine.errors import BeacError
from ..engine.machine import Machine, options_for
from ..engine.patch import Patch, load_patch, loads_patch


def patch_key(patch_id: str | None, patch_text: str | None) -> str:
    if patch_text is not None:
        return "text:" + hashlib.sha256(patch_text.encode()).hexdigest()
    return f"id:{patch_id}"


@lru_cache(maxsize=16)
def _compiled(key: str, patch_id: str | None, patch_text: str | None) -> tuple[Patch, Network]:
    del key  # the cache key; the text itself may be long
    patch = (loads_patch(patch_text, source="<inline patch>", patch_id="inline")
             if patch_text is not None else load_patch(str(patch_id)))
    return patch, compile_patch(patch)


def compiled(patch_id: str | None, patch_text: str | None) -> tuple[Patch, Network]:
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


def run_point(patch: Patch, net: Network, assignments: dict[str, Any], until: float,
              *, sample_dt: float | None = None, arrays: bool = False,
              rtol: float | None = None) -> dict[str, Any]:
    from ..analysis.runs import RunResult

    settings = parse_assignments(assignments, net)
    opts = options_for(patch, rtol=rtol, atol=rtol)
    if sample_dt is not None:
        opts.sample_dt = sample_dt
    elif not arrays and events_only(patch):
        opts.sample_dt = until          # the metrics read events: one sample is enough
    opts.validate()
    t0 = time.perf_counter()
    m = Machine(patch, settings, opts, network=net)
    if not arrays:
        m.sim.event_elements = metric_elements(patch)
    chunk = m.run_until(until)
    res = RunResult(m, chunk, until)
    out: dict[str, Any] = {"status": chunk.status, "message": chunk.message,
                           "metrics": res.metrics(),
                           "steps": m.sim.stats.get("steps"),
                           "seconds": time.perf_counter() - t0}
    fp = out["metrics"]
    out["state"] = fp.get("state") if isinstance(fp, dict) and "state" in fp else (
        "ok" if chunk.status == "ok" else "halted")
    if arrays:
        out["run"] = res.to_json()
        out["arrays"] = {"t_computer": res.times,
                         **{name: res.channel(name) for name in m.channels}}
        out["units"] = {name: c.unit for name, c in m.channels.items()}
    return out


def run_batch(task: dict[str, Any]) -> list[tuple[int, str, dict[str, Any]]]:
    """Run the points of ``task``; a failing point is reported, not raised."""
    patch, net = compiled(task.get("patch"), task.get("patch_text"))
    fixed = dict(task.get("settings") or {})
    out = []
    for idx, params in task["points"]:
        try:
            res = run_point(patch, net, {**fixed, **params}, float(task["until"]),
                            sample_dt=task.get("sample_dt"), arrays=bool(task.get("arrays")),
                            rtol=task.get("rtol"))
            if task.get("autoscale"):
                res = _autoscaled(patch, net, {**fixed, **params}, res, task)
            out.append((idx, "done", res))
        except BeacError as exc:
            out.append((idx, "failed", {"error": str(exc), "state": "error"}))
        except Exception as exc:  # a bug, not bad input: keep the trace for the record
            out.append((idx, "failed", {"error": f"{type(exc).__name__}: {exc}",
                                        "trace": traceback.format_exc(limit=5),
                                        "state": "error"}))
    return out


def _autoscaled(patch: Patch, net: Network, assignments: dict[str, Any], res: dict[str, Any],
                task: dict[str, Any]) -> dict[str, Any]:
    """``--autoscale``: a point that overloaded, rescaled (beac scale) and run again."""
    from ..analysis.autoscale import rescale_point
    until = float(task["until"])

    def again(a: dict[str, Any]) -> dict[str, Any]:
        return run_point(patch, net, a, until, sample_dt=task.get("sample_dt"),
                         arrays=bool(task.get("arrays")), rtol=task.get("rtol"))
    return rescale_point(patch, net, assignments, until, res, again, rtol=task.get("rtol"))


def warm() -> None:
    """Load the compiled kernel in a fresh worker (numba's cache) before the first task."""
    patch, net = compiled("fig06_mass_spring", None)
    run_point(patch, net, {}, 0.1)

