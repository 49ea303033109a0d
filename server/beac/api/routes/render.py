"""Figures and reports: rendered in the job service's render worker, never in here.

``rendered`` turns what the render worker gives back into a response, and
its failures into the errors a client can act on.  ``POST /api/render``
draws the console's own traces (its PNG/SVG exports).
"""

from __future__ import annotations

from collections.abc import Awaitable
from typing import Literal

from fastapi import APIRouter, HTTPException, Response

from ...engine.errors import BeacError
from ...jobs.service import FigureNotFound, RenderTimeout
from ...report.render import MEDIA_TYPES, RendererUnavailable
from ..deps import JobsDep, OwnerDep, SettingsDep
from ..schemas import FigureBody, errors

Fmt = Literal["png", "svg", "pdf"]
router = APIRouter(tags=["figures"], responses=errors(401, 403))


async def rendered(job: Awaitable[bytes], fmt: str, filename: str) -> Response:
    try:
        data = await job
    except RendererUnavailable as exc:
        raise HTTPException(503, exc.message) from None
    except RenderTimeout as exc:
        raise HTTPException(503, exc.message, headers={"Retry-After": "30"}) from None
    except FigureNotFound as exc:
        raise HTTPException(404, exc.message) from None
    return Response(data, media_type=MEDIA_TYPES[fmt],
                    headers={"Content-Disposition": f'inline; filename="{filename}"'})


@router.post("/api/render/{fmt}", responses=errors(413, 422, 503),
             summary="Render posted traces as a plotter or recorder sheet")
async def render(fmt: Fmt, body: FigureBody, jobs: JobsDep, cfg: SettingsDep,
                 owner: OwnerDep) -> Response:
    del owner   # a key is needed where keys are, but renders are nobody's jobs
    series = [*body.channels, *(s for s in (body.x, body.y) if s)]
    n = sum(len(s.volts) for s in series) + len(body.t or []) + len(body.marks)
    if n > cfg.max_render_points:
        raise BeacError(f"{n} values is more than the {cfg.max_render_points} a figure may "
                        "carry (volts, t and marks together)", field="volts")
    if body.kind == "xy":
        if body.x is None or body.y is None or len(body.x.volts) != len(body.y.volts):
            raise BeacError("an x-y figure needs 'x' and 'y' of the same length", field="x")
    elif body.t is None or not body.channels or any(len(c.volts) != len(body.t)
                                                    for c in body.channels):
        raise BeacError("a recorder figure needs 't' and channels of its length",
                        field="channels")
    for s in series:
        if s.per_volt == 0:
            raise BeacError("per_volt must be a finite non-zero number",
                            field=f"{s.name[:40]}.per_volt")
    return await rendered(jobs.render_figure(body.model_dump(), fmt), fmt, f"{body.kind}.{fmt}")
