"""Automatic scaling over REST: what ``beac scale`` prints, as JSON.

The scaling runs the patch a dozen times with ideal amplifiers (about a second
for the Pescara machine), so the route sits behind the same key as the job
endpoints, under the same cap on computer time, and runs in a render worker
(with its timeout and queue), never in the server process.
"""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, Field

from ...analysis import autoscale
from ...analysis.runs import duration_from
from ...engine.compile import parse_assignments
from ...engine.errors import SettingError
from ...jobs.points import compiled
from ...jobs.renders import Refused, RendersBusy, RenderTimeout
from ..deps import JobsDep, OwnerDep, SettingsDep
from ..schemas import errors

router = APIRouter(tags=["scale"], responses=errors(401, 403))

Scalar = float | int | str | bool


class ScaleRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    patch: str = Field(..., max_length=200, description="a patch id (/api/patches)")
    settings: dict[str, Scalar] = Field(default_factory=dict, max_length=200,
                                        description="NAME: VALUE to scale for, as --set")
    until: float | None = Field(None, description="computer seconds to measure over")
    until_real: float | None = Field(None, description="seconds of the real machine")
    headroom_v: float = Field(autoscale.DEFAULT_HEADROOM_V, description="the largest peak "
                              "any amplifier may reach, volts (1 to 50)")


@router.post("/api/scale", summary="Choose a patch's scale factors (Appendix IV)",
             responses=errors(400, 404, 413, 422, 503))
async def post_scale(req: ScaleRequest, cfg: SettingsDep, jobs: JobsDep,
                     owner: OwnerDep) -> Any:
    del owner                                   # any key that may run jobs may scale
    patch, net = await asyncio.to_thread(compiled, req.patch, None)
    assignments = {k: v for k, v in req.settings.items()}
    parse_assignments(assignments, net)         # unknown names: 422 naming the field
    alpha_t = net.namespace(parse_assignments(assignments, net)).alpha_t
    t_end = duration_from(patch, req.until, req.until_real, alpha_t)
    if t_end > cfg.max_run_computer_s:
        raise SettingError(f"{t_end:g} s of computer time is more than the "
                           f"{cfg.max_run_computer_s:g} s allowed", field="until")
    try:
        return await jobs.scale(patch.id, assignments, t_end, req.headroom_v)
    except Refused as exc:
        raise HTTPException(404, exc.message) from None
    except (RendersBusy, RenderTimeout) as exc:
        raise HTTPException(503, str(exc), headers={"Retry-After": "10"}) from None
