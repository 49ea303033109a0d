"""Batch runs: queue one, follow it, read its results, figures and report."""

from __future__ import annotations

import io
import os
from collections.abc import Iterator
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Header, HTTPException, Query, Response
from fastapi.responses import PlainTextResponse, StreamingResponse

from ...engine.errors import shown
from ...jobs.spec import RunJobRequest
from ..deps import JobsDep, OwnerDep
from ..schemas import errors
from .jobs import (
    Wait,
    cancel,
    find_job,
    job_view,
    no_such,
    points,
    run_arrays,
    submit,
    wait_job,
)
from .render import FIGURE_TYPES, Fmt, rendered

router = APIRouter(tags=["runs"], responses=errors(401, 403))
IdempotencyKey = Annotated[str | None, Header(alias="Idempotency-Key", min_length=1,
                                              max_length=200)]


def _done_run(jobs: JobsDep, jid: str, owner: str | None) -> dict[str, Any]:
    job = find_job(jobs, jid, "run", owner)
    if job["status"] != "done":
        raise HTTPException(409, f"run {shown(jid, 40)} is {job['status']}"
                                 + (f": {job['error']}" if job["error"] else ""))
    result: dict[str, Any] = points(jobs, jid, owner, "run")[0]["result"]
    return result


@router.get("/api/runs", summary="The latest runs")
def list_runs(jobs: JobsDep, owner: OwnerDep,
              limit: int = Query(50, ge=1, le=500)) -> list[dict[str, Any]]:
    return [job_view(j, "/api/runs") for j in jobs.list("run", limit, owner)]


@router.post("/api/runs", status_code=202, summary="Queue a batch run of a patch",
             responses=errors(400, 409, 413, 422, 429))
async def post_run(req: RunJobRequest, jobs: JobsDep, owner: OwnerDep,
                   idempotency_key: IdempotencyKey = None) -> Any:
    return await submit(jobs, req, idempotency_key, owner, "/api/runs")


@router.get("/api/runs/{jid}", summary="Status, progress and metrics of a run",
            responses=errors(404))
async def get_run(jid: str, jobs: JobsDep, owner: OwnerDep,
                  wait: Wait = 0.0) -> dict[str, Any]:
    job = await wait_job(jobs, jid, "run", owner, wait)
    view = job_view(job, "/api/runs")
    if job["status"] in ("done", "failed"):
        res = points(jobs, jid, owner, "run")[0]["result"] or {}
        view["result"] = res.get("run", res)
    return view


@router.delete("/api/runs/{jid}", summary="Cancel a run", responses=errors(404))
def delete_run(jid: str, jobs: JobsDep, owner: OwnerDep) -> dict[str, Any]:
    return cancel(jobs, jid, "run", owner)


@router.get("/api/runs/{jid}/result.json", summary="The run with its traces",
            responses=errors(404, 409))
def run_json(jid: str, jobs: JobsDep, owner: OwnerDep,
             points: int = Query(5000, ge=2, le=200_000)) -> dict[str, Any]:
    res = _done_run(jobs, jid, owner)
    with run_arrays(jobs, jid) as z:
        t = z["t_computer"]
        n = len(t)
        idx = np.arange(n) if n <= points else np.unique(
            np.linspace(0, n - 1, points).round().astype(int))
        traces = {"t_computer": t[idx].tolist(),
                  **{k: {"unit": res["units"].get(k, ""), "values": z[k][idx].tolist()}
                     for k in z.files if k != "t_computer"}}
    return {**res["run"], "traces": traces}


@router.get("/api/runs/{jid}/result.csv", summary="The run's traces as CSV",
            responses=errors(404, 409, ok=("text/csv",)))
def run_csv(jid: str, jobs: JobsDep, owner: OwnerDep) -> PlainTextResponse:
    res = _done_run(jobs, jid, owner)
    buf = io.StringIO()
    with run_arrays(jobs, jid) as z:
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


@router.get("/api/runs/{jid}/result.npz", summary="The run's traces as NumPy arrays",
            responses=errors(404, 409, ok=("application/zip",)))
def run_npz(jid: str, jobs: JobsDep, owner: OwnerDep) -> StreamingResponse:
    _done_run(jobs, jid, owner)
    # opened here: the file may be removed with its job (to make room) while it is sent,
    # and what is open stays readable
    try:
        f = jobs.store.arrays_path(jid).open("rb")
    except FileNotFoundError:
        raise no_such("run", jid) from None

    def chunks() -> Iterator[bytes]:
        with f:
            while data := f.read(1 << 20):
                yield data
    return StreamingResponse(chunks(), media_type="application/zip", headers={
        "Content-Length": str(os.fstat(f.fileno()).st_size),
        "Content-Disposition": f'attachment; filename="run-{jid}.npz"'})


@router.get("/api/runs/{jid}/plots/{name}.{fmt}", summary="A figure of the run",
            responses=errors(404, 409, 503, 504, ok=FIGURE_TYPES))
async def run_plot(jid: str, name: str, fmt: Fmt, jobs: JobsDep, owner: OwnerDep) -> Response:
    return await rendered(jobs.run_plot(jid, name, fmt, owner))


@router.get("/api/runs/{jid}/report.{fmt}", summary="The run's report (HTML or PDF)",
            responses=errors(404, 409, 503, 504, ok=("text/html", "application/pdf")))
async def run_report(jid: str, fmt: Literal["html", "pdf"], jobs: JobsDep,
                     owner: OwnerDep) -> Response:
    return await rendered(jobs.run_report(jid, fmt, owner))
