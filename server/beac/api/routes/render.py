"""Figures and reports: made in the job service's render workers, never in here.

``rendered`` turns what a render worker gives back into a response, and its
failures into errors a client can act on.  ``POST /api/render`` draws the
console's own traces (its PNG/SVG exports).
"""

from __future__ import annotations

from collections.abc import Awaitable
from typing import Literal

from fastapi import APIRouter, HTTPException, Response

from ...jobs.renders import FigureNotFound, Rendered, RenderFailed, RendersBusy, RenderTimeout
from ...jobs.service import JobNotDone, JobNotFound
from ...report.render import RendererUnavailable
from ..deps import JobsDep, OwnerDep
from ..schemas import FigureBody, errors

Fmt = Literal["png", "svg", "pdf"]
FIGURE_TYPES = ("image/png", "image/svg+xml", "application/pdf")
router = APIRouter(tags=["figures"], responses=errors(401, 403))


async def rendered(job: Awaitable[Rendered]) -> Response:
    try:
        r = await job
    except (JobNotFound, FigureNotFound) as exc:
        raise HTTPException(404, exc.message) from None
    except JobNotDone as exc:
        raise HTTPException(409, exc.message) from None
    except RendererUnavailable as exc:
        raise HTTPException(503, exc.message) from None
    except RendersBusy as exc:
        raise HTTPException(503, str(exc), headers={"Retry-After": "10"}) from None
    except RenderTimeout as exc:
        raise HTTPException(504, str(exc)) from None
    except RenderFailed as exc:
        raise HTTPException(500, f"the render failed: {exc}") from None
    return Response(r.data, media_type=r.media_type,
                    headers={"Content-Disposition": f'inline; filename="{r.filename}"'})


@router.post("/api/render/{fmt}", responses=errors(400, 413, 422, 503, 504, ok=FIGURE_TYPES),
             summary="Render posted traces as a plotter or recorder sheet")
async def render(fmt: Fmt, body: FigureBody, jobs: JobsDep, owner: OwnerDep) -> Response:
    del owner   # a key is needed where keys are, but a render is nobody's job
    return await rendered(jobs.render_figure(body.model_dump(), fmt))
