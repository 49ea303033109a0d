"""Jobs as the server and the CLI use them: validate, store, run, read back."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..engine.errors import BeacError
from .executor import make_executor
from .runner import JobRunner
from .spec import Limits, RunJobRequest, SweepRequest, validate_run, validate_sweep
from .store import JobStore


class JobsBusy(BeacError):
    """Too many unfinished jobs: try later."""


class IdempotencyConflict(BeacError):
    """An Idempotency-Key reused with a different request."""


class JobService:
    def __init__(self, store_dir: str | Path, limits: Limits, *, max_active: int = 8,
                 workers: int | None = None, dask: str | None = None) -> None:
        self.store = JobStore(store_dir)
        self.limits = limits
        self.max_active = max_active
        self.runner = JobRunner(self.store, lambda: make_executor(dask, workers))

    def resume(self) -> int:
        """Carry on with the jobs a previous process left unfinished."""
        n = len(self.store.active())
        if n:
            self.runner.wake()
        return n

    def submit(self, req: RunJobRequest | SweepRequest, key: str | None = None
               ) -> tuple[dict[str, Any], bool]:
        v = validate_run(req, self.limits) if isinstance(req, RunJobRequest) \
            else validate_sweep(req, self.limits)
        known = key is not None and self.store.has_key(key)
        if not known and self.store.count_active() >= self.max_active:
            raise JobsBusy(f"{self.max_active} jobs are already queued or running (the cap): "
                           "wait for one to finish or cancel one", field="jobs")
        body = {**v.request, "until_computer_s": v.until}
        try:
            job, created = self.store.create(v.kind, body, v.hash, v.points, key)
        except KeyError:
            raise IdempotencyConflict(f"Idempotency-Key {key!r} was used for a different "
                                      "request; use a new key", field="Idempotency-Key") from None
        if created:
            self.runner.wake()
        return job, created

    def close(self) -> None:
        self.runner.stop()
        self.store.close()


# -- interim: renders in the server process (replaced by the render worker) ------------
class FigureNotFound(BeacError):
    """No figure of that name for this run or sweep."""


class RenderTimeout(BeacError):
    """A render took longer than its limit."""


def _interim_result(req: dict[str, Any]) -> Any:
    from ..analysis.runs import run_patch
    from ..engine.patch import loads_patch
    patch = loads_patch(req["patch_text"], source="<inline patch>", patch_id="inline") \
        if req.get("patch_text") else req["patch"]
    return run_patch(patch, dict(req.get("settings", {})), until=req["until_computer_s"],
                     sample_dt=req.get("sample_dt"), rtol=req.get("rtol"))


async def _interim_run_plot(job: dict[str, Any], name: str, fmt: str) -> bytes:
    import asyncio

    from ..report.figures import run_figure, run_figure_names
    from ..report.render import renderer

    def make() -> bytes:
        res = _interim_result(job["request"])
        try:
            fig = run_figure(res, name)
        except KeyError:
            raise FigureNotFound(f"no figure '{name}': use one of "
                                 f"{', '.join(run_figure_names(res))}") from None
        return renderer().figure(fig, fmt)
    return await asyncio.to_thread(make)


async def _interim_run_report(job: dict[str, Any], fmt: str) -> bytes:
    import asyncio

    from ..report import document

    def make() -> bytes:
        rep = document.build(_interim_result(job["request"]))
        return document.to_html(rep).encode() if fmt == "html" else document.to_pdf(rep)
    return await asyncio.to_thread(make)


async def _interim_sweep_map(self: JobService, job: dict[str, Any], metric: str,
                             fmt: str) -> bytes:
    import asyncio

    from ..report.render import renderer
    from . import tables

    def make() -> bytes:
        try:
            fig = tables.map_figure(job, self.store.points(job["id"]), metric)
        except KeyError:
            raise FigureNotFound(f"no metric '{metric}' in this sweep's table") from None
        return renderer().figure(fig, fmt)
    return await asyncio.to_thread(make)


async def _interim_render_figure(body: dict[str, Any], fmt: str) -> bytes:
    import asyncio

    import numpy as np

    from ..report.figures import Series, time_figure, xy_figure
    from ..report.render import renderer

    def series(s: dict[str, Any]) -> Series:
        v = np.array([np.nan if x is None else x for x in s["volts"]], dtype=float)
        return Series(s["name"], s["label"] or s["name"], s["unit"], abs(s["per_volt"]), v)

    def make() -> bytes:
        if body["kind"] == "xy":
            fig = xy_figure(series(body["x"]), series(body["y"]), title=body["title"])
        else:
            fig = time_figure(np.array(body["t"], dtype=float),
                              [series(c) for c in body["channels"]], title=body["title"],
                              marks=body["marks"])
        return renderer().figure(fig, fmt)
    return await asyncio.to_thread(make)


JobService.run_plot = staticmethod(_interim_run_plot)  # type: ignore[attr-defined]
JobService.run_report = staticmethod(_interim_run_report)  # type: ignore[attr-defined]
JobService.sweep_map = _interim_sweep_map  # type: ignore[attr-defined]
JobService.render_figure = staticmethod(_interim_render_figure)  # type: ignore[attr-defined]
_submit = JobService.submit
JobService.submit = lambda self, req, key=None, owner=None: _submit(self, req, key)  # type: ignore
