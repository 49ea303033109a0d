"""Parameter sweeps: queue one, follow it, its table and its map."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

from fastapi import APIRouter, HTTPException, Query, Response

from ...engine.errors import shown
from ...jobs import tables
from ...jobs.service import HEAVY_TABLE_ROWS, JobService
from ...jobs.spec import SweepRequest
from ...jobs.store import FINAL
from ..deps import JobsDep, OwnerDep
from ..schemas import errors
from .jobs import Wait, cancel, find_job, job_view, json_body, points, submit, wait_job
from .render import FIGURE_TYPES, Fmt, rendered
from .runs import IdempotencyKey

router = APIRouter(tags=["sweeps"], responses=errors(401, 403))


@router.get("/api/sweeps", summary="The latest sweeps")
def list_sweeps(jobs: JobsDep, owner: OwnerDep,
                limit: int = Query(50, ge=1, le=500)) -> list[dict[str, Any]]:
    return [job_view(j, "/api/sweeps") for j in jobs.list("sweep", limit, owner)]


@router.post("/api/sweeps", status_code=202, summary="Queue a parameter sweep",
             responses=errors(400, 409, 413, 422, 429))
async def post_sweep(req: SweepRequest, jobs: JobsDep, owner: OwnerDep,
                     idempotency_key: IdempotencyKey = None) -> Any:
    return await submit(jobs, req, idempotency_key, owner, "/api/sweeps")


@router.get("/api/sweeps/{jid}", summary="Progress and the table of points",
            responses=errors(404, 422))
async def get_sweep(jid: str, jobs: JobsDep, owner: OwnerDep,
                    along: str | None = Query(None, max_length=80, description="also give the "
                                              "steady range of this swept name for each value "
                                              "of the others"),
                    wait: Wait = 0.0) -> Response:
    job = await wait_job(jobs, jid, "sweep", owner, wait)

    def build() -> bytes:
        # a table of 20,000 points (7 MB of JSON): read, tabled and written off the event
        # loop, a row at a time (one call of the JSON writer over all of it would hold the
        # interpreter lock, and so the event loop, for a tenth of a second)
        pts = points(jobs, jid, owner, "sweep")
        cols, rows = tables.rows(job, pts)
        view = job_view(job, "/api/sweeps")
        view.update(columns=cols, units=tables.units(job, pts))
        if along is not None:
            if along not in tables.swept_names(job, pts):
                raise HTTPException(422, f"{shown(along, 40)} is not swept in this sweep")
            view["steady_ranges"] = tables.steady_ranges(job, pts, along)
        return json_body(view, "table", rows)
    body = await _table(jobs, job, ("json", along), build)
    return Response(body, media_type="application/json")


async def _table(jobs: JobService, job: dict[str, Any], view: tuple[Any, ...],
                 build: Callable[[], bytes]) -> bytes:
    """A view of a sweep's table as sent, built by ``build`` off the event loop.

    A heavy one (past HEAVY_TABLE_ROWS) is built one at a time and kept by what it shows
    (a finished sweep's never changes); a running sweep's is built again at most every
    ``jobs.tables.running_s``, a request in between getting the last build.
    """
    if job["n_points"] <= HEAVY_TABLE_ROWS:
        return await asyncio.to_thread(build)
    # what the table shows: the job may be seen by this owner (the caller checked)
    jid = job["id"]
    key = (jid, job["updated"], job["status"], job["n_done"], job["n_failed"], view)
    async with jobs.tables.turn():
        body = jobs.tables.get(key)
        if body is None and job["status"] not in FINAL:
            body = jobs.tables.recent((jid, view))
        if body is None:
            body = await asyncio.to_thread(build)
            jobs.tables.put(key, body, view=(jid, view))
    return body


@router.get("/api/sweeps/{jid}/table.csv", summary="The table of points as CSV",
            responses=errors(404, ok=("text/csv",)))
async def sweep_csv(jid: str, jobs: JobsDep, owner: OwnerDep) -> Response:
    job = find_job(jobs, jid, "sweep", owner)

    def build() -> bytes:
        cols, rows = tables.rows(job, points(jobs, jid, owner, "sweep"))
        return tables.to_csv(cols, rows).encode()
    body = await _table(jobs, job, ("csv",), build)
    return Response(body, media_type="text/csv; charset=utf-8", headers={
        "Content-Disposition": f'attachment; filename="sweep-{jid}.csv"'})


@router.get("/api/sweeps/{jid}/plots/map.{fmt}", summary="The sweep's map (state heat map)",
            responses=errors(404, 503, 504, ok=FIGURE_TYPES))
async def sweep_map(jid: str, fmt: Fmt, jobs: JobsDep, owner: OwnerDep,
                    metric: str = Query("state", max_length=80)) -> Response:
    return await rendered(jobs.sweep_map(jid, metric, fmt, owner))


@router.delete("/api/sweeps/{jid}", summary="Cancel a sweep (its table stays as it is)",
               responses=errors(404))
def delete_sweep(jid: str, jobs: JobsDep, owner: OwnerDep) -> dict[str, Any]:
    return cancel(jobs, jid, "sweep", owner)
