"""What the run and sweep routes share: submitting, finding a job, its view, long polls.

A long poll (``?wait=``) waits on the event loop (:meth:`JobService.wait`), not in a
worker thread, so any number of them leave the thread pool (and ``/healthz``) alone.
A job another key made is answered exactly as a job that does not exist.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Annotated, Any

import numpy as np
from fastapi import HTTPException, Query
from fastapi.responses import JSONResponse

from ...engine.errors import shown
from ...jobs.service import IdempotencyConflict, JobsBusy, JobService
from ...jobs.spec import RunJobRequest, SweepRequest

# a long poll's ``?wait=``: seconds, finite (NaN would pass neither bound and be refused as
# past the upper one)
Wait = Annotated[float, Query(ge=0.0, le=60.0, allow_inf_nan=False,
                              description="seconds to wait for the job to end (0 to 60)")]


def job_view(job: dict[str, Any], base: str) -> dict[str, Any]:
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


def json_body(view: dict[str, Any], key: str, rows: list[Any]) -> bytes:
    """``view`` with ``rows`` under ``key``, written as JSON one row at a time (as
    FastAPI writes a response: UTF-8, no NaN)."""
    def dump(x: Any) -> str:
        return json.dumps(x, ensure_ascii=False, allow_nan=False, separators=(",", ":"))
    head = dump(view)[:-1]
    body = f"{head}{',' if view else ''}{dump(key)}:[{','.join(dump(r) for r in rows)}]}}"
    return body.encode("utf-8")


def no_such(kind: str, jid: str) -> HTTPException:
    """The 404 of a job of ``kind`` this owner may not see, never had, or no longer has
    (removed to make room in the store)."""
    return HTTPException(404, f"no {kind} {shown(jid, 40)}")


def find_job(service: JobService, jid: str, kind: str, owner: str | None) -> dict[str, Any]:
    """The job ``jid`` of this kind that ``owner`` may see, or 404."""
    job = service.get(jid, owner, kind)
    if job is None:
        raise no_such(kind, jid)
    return job


async def wait_job(service: JobService, jid: str, kind: str, owner: str | None,
                   wait: float) -> dict[str, Any]:
    """The job, after waiting up to ``wait`` seconds for it to finish."""
    job = await service.wait(jid, wait, owner, kind) if wait else service.get(jid, owner, kind)
    if job is None:
        raise no_such(kind, jid)
    return job


async def submit(service: JobService, req: RunJobRequest | SweepRequest, key: str | None,
                 owner: str | None, base: str) -> JSONResponse:
    """Validate and queue (validation compiles the patch: off the event loop)."""
    try:
        job, created = await asyncio.to_thread(service.submit, req, key, owner)
    except JobsBusy as exc:
        raise HTTPException(429, exc.message, headers={"Retry-After": "5"}) from None
    except IdempotencyConflict as exc:
        raise HTTPException(409, exc.message) from None
    view = job_view(job, base)
    return JSONResponse(view, status_code=202 if created else 200,
                        headers={"Location": view["links"]["self"]})


def cancel(service: JobService, jid: str, kind: str, owner: str | None) -> dict[str, Any]:
    job = service.cancel(jid, owner, kind)
    if job is None:
        raise no_such(kind, jid)
    return job_view(job, f"/api/{kind}s")


def points(service: JobService, jid: str, owner: str | None, kind: str
           ) -> list[dict[str, Any]]:
    """The job's points, or 404 (a job seen a moment ago may since have been removed to
    make room in the store)."""
    pts = service.points(jid, owner)
    if not pts:
        raise no_such(kind, jid)
    return pts


@contextmanager
def run_arrays(service: JobService, jid: str) -> Iterator[Any]:
    """A run's stored traces (NumPy's lazy ``NpzFile``), or 404 if they went with their
    job meanwhile."""
    try:
        z = np.load(service.store.arrays_path(jid))
    except FileNotFoundError:
        raise no_such("run", jid) from None
    with z:
        yield z
