"""Automatic scaling over REST: what ``beac scale`` prints, as JSON.

The scaling runs the patch a dozen times with ideal amplifiers (about a second
for the Pescara machine), so the route sits behind the same key as the job
endpoints and under the same cap on computer time.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field
from starlette.concurrency import run_in_threadpool

from ...analysis import autoscale
from ...analysis.runs import duration_from
from ...engine.compile import parse_assignments
from ...engine.errors import SettingError
from ...jobs.points import compiled
from ..deps import OwnerDep, SettingsDep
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
             responses=errors(413, 422))
async def post_scale(req: ScaleRequest, cfg: SettingsDep, owner: OwnerDep) -> dict[str, Any]:
    del owner                                   # any key that may run jobs may scale
    patch, net = compiled(req.patch, None)
    assignments = {k: v for k, v in req.settings.items()}
    parse_assignments(assignments, net)         # unknown names: 422 naming the field
    alpha_t = net.namespace(parse_assignments(assignments, net)).alpha_t
    t_end = duration_from(patch, req.until, req.until_real, alpha_t)
    if t_end > cfg.max_run_computer_s:
        raise SettingError(f"{t_end:g} s of computer time is more than the "
                           f"{cfg.max_run_computer_s:g} s allowed", field="until")
    s = await run_in_threadpool(autoscale.choose, patch, assignments, until=t_end,
                                headroom_v=req.headroom_v)
    out = s.to_json()
    out["worksheet"] = autoscale.worksheet(s)
    return out
