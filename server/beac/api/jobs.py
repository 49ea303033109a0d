"""Batch runs, sweeps, their results, plots and reports, and figure rendering.

``POST /api/runs`` and ``POST /api/sweeps`` validate the whole request, store
the job and return 202 with its id; an ``Idempotency-Key`` header makes a
retried submission return the same job.  Results come back as JSON, CSV and
NPZ; plots and reports are rendered on request (a run is deterministic: its
figures are drawn from the same run computed again, kept in a small cache).

When the server binds to anything but loopback, every job endpoint needs
the ``X-API-Key`` header to equal the ``BEAC_API_KEY`` setting (and is
refused while no key is set).
"""

from __future__ import annotations

import io
import math
import secrets
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from fastapi import APIRouter, Depends, Header, HTTPException, Query, Response
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse
from pydantic import BaseModel, ConfigDict, Field

from ..analysis.runs import RunResult, run_patch
from ..engine.errors import BeacError
from ..engine.patch import loads_patch
from ..jobs import tables
from ..jobs.service import IdempotencyConflict, JobsBusy, JobService
from ..jobs.spec import RunJobRequest, SweepRequest
from ..jobs.store import ACTIVE
from ..report import document
from ..report.figures import Series, run_figure, run_figure_names, time_figure, xy_figure
from ..report.render import MEDIA_TYPES, RendererUnavailable, renderer
from .settings import ServerSettings

Fmt = Literal["png", "svg", "pdf"]


class SeriesBody(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str = Field(..., max_length=40)
    label: str = Field("", max_length=80)
    unit: str = Field("", max_length=40)
    per_volt: float = Field(1.0, description="physical units per volt")
    volts: list[float | None]


class FigureBody(BaseModel):
    """A figure drawn from the console's own traces (what it has on paper)."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["xy", "recorder"]
    title: str = Field("", max_length=200)
    x: SeriesBody | None = None
    y: SeriesBody | None = None
    t: list[float] | None = None
    channels: list[SeriesBody] = Field(default_factory=list, max_length=8)
    marks: list[float] = Field(default_factory=list, max_length=5000)


def _series(s: SeriesBody) -> Series:
    v = np.array([np.nan if x is None else x for x in s.volts], dtype=float)
    if not math.isfinite(s.per_volt) or s.per_volt == 0:
        raise BeacError("per_volt must be a finite non-zero number", field=f"{s.name}.per_volt")
    return Series(s.name, s.label or s.name, s.unit, abs(s.per_volt), v)


def _job_view(job: dict[str, Any], base: str) -> dict[str, Any]:
    out = {k: job[k] for k in ("id", "kind", "status", "created", "updated", "n_points",
                               "n_done", "n_failed", "error")}
    out["progress"] = (job["n_done"] + job["n_failed"]) / max(job["n_points"], 1)
    out["request"] = job["request"]
    jid = job["id"]
    if job["kind"] == "run":
        out["links"] = {"self": f"{base}/{jid}", "json": f"{base}/{jid}/result.json",
                        "csv": f"{base}/{jid}/result.csv", "npz": f"{base}/{jid}/result.npz",
                        "report_html": f"{base}/{jid}/report.html",
                        "report_pdf": f"{base}/{jid}/report.pdf",
                        "plots": f"{base}/{jid}/plots/{{name}}.{{png,svg,pdf}}"}
    else:
        out["links"] = {"self": f"{base}/{jid}", "csv": f"{base}/{jid}/table.csv",
                        "map": f"{base}/{jid}/plots/map.png"}
    return out


def session_assignments(settings: Any) -> dict[str, Any]:
    """A machine's settings as NAME: VALUE assignments (what ``--set`` takes)."""
    out: dict[str, Any] = dict(settings.pots)
    for name, val in settings.params.items():
        out[name] = f"{val:~}" if hasattr(val, "units") else val
    if settings.all_errors is not None:
        out["errors"] = "on" if settings.all_errors else "off"
    for eid, fields in settings.errors.items():
        for k, v in fields.items():
            out[f"{eid}.errors" if k == "enabled" else f"{eid}.{k}"] = (
                ("on" if v else "off") if k == "enabled" else v)
    return out


def jobs_router(cfg: ServerSettings, service: JobService, sessions: Any) -> APIRouter:
    def require_key(x_api_key: str | None = Header(None)) -> None:
        if cfg.loopback:
            return
        if not cfg.api_key:
            raise HTTPException(403, "the job endpoints are off: the server binds beyond "
                                     "loopback and BEAC_API_KEY is not set")
        if x_api_key is None or not secrets.compare_digest(x_api_key, cfg.api_key):
            raise HTTPException(401, "missing or wrong X-API-Key header")

    r = APIRouter(dependencies=[Depends(require_key)])
    cache: OrderedDict[str, RunResult] = OrderedDict()
    cache_lock = threading.Lock()

    def _job(jid: str, kind: str, wait: float = 0.0) -> dict[str, Any]:
        """The job, after waiting up to ``wait`` seconds for it to finish (a long poll)."""
        job = service.store.get(jid)
        if job is None or job["kind"] != kind:
            raise HTTPException(404, f"no {kind} '{jid}'")
        if wait and job["status"] in ACTIVE:
            job = service.runner.wait(jid, wait) or job
        return job

    def _cancel(jid: str, kind: str) -> dict[str, Any]:
        _job(jid, kind)
        service.store.cancel(jid)
        return _job_view(_job(jid, kind), f"/api/{kind}s")

    def _done_run(jid: str) -> tuple[dict[str, Any], dict[str, Any]]:
        job = _job(jid, "run")
        if job["status"] != "done":
            raise HTTPException(409, f"run '{jid}' is {job['status']}"
                                     + (f": {job['error']}" if job["error"] else ""))
        return job, service.store.points(jid)[0]["result"]

    def _result(job: dict[str, Any]) -> RunResult:
        with cache_lock:
            if job["id"] in cache:
                cache.move_to_end(job["id"])
                return cache[job["id"]]
        req = job["request"]
        patch = loads_patch(req["patch_text"], source="<inline patch>", patch_id="inline") \
            if req.get("patch_text") else req["patch"]
        res = run_patch(patch, dict(req.get("settings", {})), until=req["until_computer_s"],
                        sample_dt=req.get("sample_dt"), rtol=req.get("rtol"))
        with cache_lock:
            cache[job["id"]] = res
            while len(cache) > 4:
                cache.popitem(last=False)
        return res

    def _rendered(make: Callable[[], bytes], fmt: str, filename: str) -> Response:
        """What the headless Chromium makes, or 503 with what to install without it."""
        try:
            data = make()
        except RendererUnavailable as exc:
            raise HTTPException(503, exc.message) from None
        return Response(data, media_type=MEDIA_TYPES[fmt],
                        headers={"Content-Disposition": f'inline; filename="{filename}"'})

    def _render(fig: Any, fmt: str, filename: str) -> Response:
        return _rendered(lambda: renderer().figure(fig, fmt), fmt, filename)

    def _submit(req: RunJobRequest | SweepRequest, key: str | None, base: str) -> JSONResponse:
        if key is not None and not (0 < len(key) <= 200):
            raise BeacError("Idempotency-Key must be 1 to 200 characters",
                            field="Idempotency-Key")
        try:
            job, created = service.submit(req, key)
        except JobsBusy as exc:
            raise HTTPException(429, exc.message) from None
        except IdempotencyConflict as exc:
            raise HTTPException(409, exc.message) from None
        view = _job_view(job, base)
        return JSONResponse(view, status_code=202 if created else 200,
                            headers={"Location": view["links"]["self"]})

    # -- runs -------------------------------------------------------------------------
    @r.get("/api/runs", summary="The latest runs")
    def list_runs(limit: int = Query(50, ge=1, le=500)) -> list[dict[str, Any]]:
        return [_job_view(j, "/api/runs") for j in service.store.list("run", limit)]

    @r.get("/api/sweeps", summary="The latest sweeps")
    def list_sweeps(limit: int = Query(50, ge=1, le=500)) -> list[dict[str, Any]]:
        return [_job_view(j, "/api/sweeps") for j in service.store.list("sweep", limit)]

    @r.post("/api/runs", status_code=202, summary="Queue a batch run of a patch")
    def post_run(req: RunJobRequest,
                 idempotency_key: str | None = Header(None, alias="Idempotency-Key")
                 ) -> JSONResponse:
        return _submit(req, idempotency_key, "/api/runs")

    @r.get("/api/runs/{jid}", summary="Status, progress and metrics of a run")
    def get_run(jid: str, wait: float = Query(0.0, ge=0.0, le=60.0,
                                              description="seconds to wait for the end")
                ) -> dict[str, Any]:
        job = _job(jid, "run", wait)
        view = _job_view(job, "/api/runs")
        if job["status"] in ("done", "failed"):
            res = service.store.points(jid)[0]["result"] or {}
            view["result"] = res.get("run", res)
        return view

    @r.delete("/api/runs/{jid}", summary="Cancel a run")
    def delete_run(jid: str) -> dict[str, Any]:
        return _cancel(jid, "run")

    @r.get("/api/runs/{jid}/result.json", summary="The run with its traces")
    def run_json(jid: str, points: int = Query(5000, ge=2, le=200_000)) -> dict[str, Any]:
        _, res = _done_run(jid)
        with np.load(service.store.arrays_path(jid)) as z:
            t = z["t_computer"]
            n = len(t)
            idx = np.arange(n) if n <= points else np.unique(
                np.linspace(0, n - 1, points).round().astype(int))
            traces = {"t_computer": t[idx].tolist(),
                      **{k: {"unit": res["units"].get(k, ""), "values": z[k][idx].tolist()}
                         for k in z.files if k != "t_computer"}}
        return {**res["run"], "traces": traces}

    @r.get("/api/runs/{jid}/result.csv", summary="The run's traces as CSV")
    def run_csv(jid: str) -> PlainTextResponse:
        _, res = _done_run(jid)
        buf = io.StringIO()
        with np.load(service.store.arrays_path(jid)) as z:
            names = [k for k in z.files if k != "t_computer"]
            alpha_t = float(res["run"]["alpha_t"])
            cols = [z["t_computer"], z["t_computer"] / alpha_t, *(z[k] for k in names)]
            head = ["t_computer [s]", "t_real [s]",
                    *(f"{k} [{res['units'].get(k, '')}]" for k in names)]
            buf.write(",".join(head) + "\n")
            np.savetxt(buf, np.column_stack(cols), delimiter=",", fmt="%.10g")
        return PlainTextResponse(buf.getvalue(), media_type="text/csv",
                                 headers={"Content-Disposition":
                                          f'attachment; filename="run-{jid}.csv"'})

    @r.get("/api/runs/{jid}/result.npz", summary="The run's traces as NumPy arrays")
    def run_npz(jid: str) -> FileResponse:
        _done_run(jid)
        return FileResponse(service.store.arrays_path(jid), media_type="application/zip",
                            filename=f"run-{jid}.npz")

    @r.get("/api/runs/{jid}/plots/{name}.{fmt}", summary="A figure of the run")
    def run_plot(jid: str, name: str, fmt: Fmt) -> Response:
        job, _ = _done_run(jid)
        res = _result(job)
        try:
            fig = run_figure(res, name)
        except KeyError:
            raise HTTPException(404, f"no figure '{name}': use one of "
                                f"{', '.join(run_figure_names(res))}, or Y-X of two "
                                f"channels ({', '.join(res.machine.channels)})") from None
        return _render(fig, fmt, f"{jid}-{name}.{fmt}")

    @r.get("/api/runs/{jid}/report.{fmt}", summary="The run's report (HTML or PDF)")
    def run_report(jid: str, fmt: Literal["html", "pdf"]) -> Response:
        job, _ = _done_run(jid)
        rep = document.build(_result(job))
        if fmt == "html":
            return Response(document.to_html(rep), media_type=MEDIA_TYPES["html"])
        return _rendered(lambda: document.to_pdf(rep), "pdf", f"report-{jid}.pdf")

    # -- sweeps -----------------------------------------------------------------------
    @r.post("/api/sweeps", status_code=202, summary="Queue a parameter sweep")
    def post_sweep(req: SweepRequest,
                   idempotency_key: str | None = Header(None, alias="Idempotency-Key")
                   ) -> JSONResponse:
        return _submit(req, idempotency_key, "/api/sweeps")

    @r.get("/api/sweeps/{jid}", summary="Progress and the table of points")
    def get_sweep(jid: str, along: str | None = Query(None, description="also give the "
                  "steady range of this swept name for each value of the others"),
                  wait: float = Query(0.0, ge=0.0, le=60.0)) -> dict[str, Any]:
        job = _job(jid, "sweep", wait)
        pts = service.store.points(jid)
        cols, rows = tables.rows(job, pts)
        view = _job_view(job, "/api/sweeps")
        view.update(columns=cols, units=tables.units(job, pts), table=rows)
        if along is not None:
            if along not in tables.swept_names(job, pts):
                raise HTTPException(422, f"'{along}' is not swept in this sweep")
            view["steady_ranges"] = tables.steady_ranges(job, pts, along)
        return view

    @r.get("/api/sweeps/{jid}/table.csv", summary="The table of points as CSV")
    def sweep_csv(jid: str) -> PlainTextResponse:
        job = _job(jid, "sweep")
        cols, rows = tables.rows(job, service.store.points(jid))
        return PlainTextResponse(tables.to_csv(cols, rows), media_type="text/csv",
                                 headers={"Content-Disposition":
                                          f'attachment; filename="sweep-{jid}.csv"'})

    @r.get("/api/sweeps/{jid}/plots/map.{fmt}", summary="The sweep's map (state heat map)")
    def sweep_map(jid: str, fmt: Fmt, metric: str = "state") -> Response:
        job = _job(jid, "sweep")
        try:
            fig = tables.map_figure(job, service.store.points(jid), metric)
        except KeyError:
            raise HTTPException(404, f"no metric '{metric}' in this sweep's table") from None
        return _render(fig, fmt, f"sweep-{jid}-map.{fmt}")

    @r.delete("/api/sweeps/{jid}", summary="Cancel a sweep (its table stays as it is)")
    def delete_sweep(jid: str) -> dict[str, Any]:
        return _cancel(jid, "sweep")

    @r.post("/api/sessions/{sid}/report", status_code=202,
            summary="Queue a run of a session's patch and settings, for its report")
    def session_report(sid: str) -> JSONResponse:
        """The run starts from RESET with the session's present settings and lasts as long
        as the session has run (or the patch's default duration if it has not)."""
        s = sessions.get(sid)
        if s is None:
            raise HTTPException(404, f"no session '{sid}' (it may have expired)")
        with s.lock:
            m = s.machine
            req = RunJobRequest(patch=m.patch.id, settings=session_assignments(m.settings),
                                until=m.t if m.t > 0 else None)
        return _submit(req, None, "/api/runs")

    # -- figures from posted traces (the console's exports) -----------------------------
    @r.post("/api/render/{fmt}", summary="Render posted traces as a plotter or recorder sheet")
    def render(fmt: Fmt, body: FigureBody) -> Response:
        n = sum(len(s.volts) for s in [*body.channels, *(x for x in (body.x, body.y) if x)])
        if n > cfg.max_render_points:
            raise BeacError(f"{n} points is more than the {cfg.max_render_points} a figure may "
                            "carry", field="volts")
        if body.kind == "xy":
            if body.x is None or body.y is None or len(body.x.volts) != len(body.y.volts):
                raise BeacError("an x-y figure needs 'x' and 'y' of the same length",
                                field="x")
            fig = xy_figure(_series(body.x), _series(body.y), title=body.title)
        else:
            if body.t is None or not body.channels or any(len(c.volts) != len(body.t)
                                                          for c in body.channels):
                raise BeacError("a recorder figure needs 't' and channels of its length",
                                field="channels")
            fig = time_figure(np.array(body.t, dtype=float),
                              [_series(c) for c in body.channels], title=body.title,
                              marks=body.marks)
        return _render(fig, fmt, f"{body.kind}.{fmt}")

    return r
