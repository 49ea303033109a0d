"""What the run and sweep routes share: submitting, finding a job, its view, long polls.

A long poll (``?wait=``) waits on the event loop, not in a worker thread, so
any number of them leave the thread pool (and ``/healthz``) alone.
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

from fastapi import HTTPException
from fastapi.responses import JSONResponse

from ...engine.errors import BeacError
from ...jobs.service import IdempotencyConflict, JobsBusy, JobService
from ...jobs.spec import RunJobRequest, SweepRequest
from ...jobs.store import ACTIVE

POLL_S = 0.1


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


def find_job(service: JobService, jid: str, kind: str, owner: str | None) -> dict[str, Any]:
    """The job ``jid`` of this kind that ``owner`` may see, or 404."""
    job = service.store.get(jid, owner=owner)
    if job is None or job["kind"] != kind:
        raise HTTPException(404, f"no {kind} '{jid[:40]}'")
    return job


async def wait_job(service: JobService, jid: str, kind: str, owner: str | None,
                   wait: float) -> dict[str, Any]:
    """The job, after waiting up to ``wait`` seconds for it to finish."""
    job = find_job(service, jid, kind, owner)
    end = time.monotonic() + wait
    while job["status"] in ACTIVE and time.monotonic() < end:
        await asyncio.sleep(POLL_S)
        job = find_job(service, jid, kind, owner)
    return job


async def submit(service: JobService, req: RunJobRequest | SweepRequest, key: str | None,
                 owner: str | None, base: str) -> JSONResponse:
    """Validate and queue (validation compiles the patch: off the event loop)."""
    if key is not None and not (0 < len(key) <= 200):
        raise BeacError("Idempotency-Key must be 1 to 200 characters", field="Idempotency-Key")
    try:
        job, created = await asyncio.to_thread(service.submit, req, key, owner=owner)
    except JobsBusy as exc:
        raise HTTPException(429, exc.message, headers={"Retry-After": "5"}) from None
    except IdempotencyConflict as exc:
        raise HTTPException(409, exc.message) from None
    view = job_view(job, base)
    return JSONResponse(view, status_code=202 if created else 200,
                        headers={"Location": view["links"]["self"]})


def cancel(service: JobService, jid: str, kind: str, owner: str | None) -> dict[str, Any]:
    find_job(service, jid, kind, owner)
    service.store.cancel(jid)
    return job_view(find_job(service, jid, kind, owner), f"/api/{kind}s")
