"""The patch library: the list, and one patch described for a console."""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import Any, TypeVar

from fastapi import APIRouter, HTTPException, Response
from fastapi.encoders import jsonable_encoder
from fastapi.responses import JSONResponse

from ...engine.compile import compile_patch
from ...engine.errors import PatchError
from ...engine.patch import Patch, list_patches, load_runnable
from ..schemas import errors

router = APIRouter(tags=["patches"])
T = TypeVar("T")


def runnable(patch_id: str) -> Patch:
    """load_runnable, with an unknown or non-runnable id as 404."""
    return found(load_runnable, patch_id)


def found(load: Callable[[str], T], patch_id: str) -> T:
    """``load(patch_id)``, with an unknown or non-runnable id as 404."""
    try:
        return load(patch_id)
    except PatchError as exc:
        if exc.field == "patch":
            raise HTTPException(404, exc.message) from None
        raise


@lru_cache(maxsize=1)
def _listing() -> list[dict[str, str]]:
    return [{"id": p.id, "title": p.title, "figure": p.figure, "group": p.group,
             "section": p.section, "description": p.description} for p in list_patches()]


@router.get("/api/patches")
def patches() -> list[dict[str, str]]:
    return _listing()


@router.get("/api/patches/{patch_id}", responses=errors(404),
            response_class=JSONResponse)
async def patch_detail(patch_id: str) -> Response:
    # on the event loop: a described patch is bytes kept (microseconds), and the first
    # request of each patch compiles it once (about 30 ms), where 200 threads of a class
    # opening the console at once would each compile it, taking turns at the GIL
    return Response(found(_detail_json, patch_id), media_type="application/json")


@lru_cache(maxsize=256)
def _detail_json(patch_id: str) -> bytes:
    return JSONResponse(jsonable_encoder(_detail(patch_id))).body


def _detail(patch_id: str) -> dict[str, Any]:
    """One library patch described (kept as JSON by :func:`_detail_json`: a patch costs
    about 30 ms to compile; the library is read-only while the server runs, as for the
    list)."""
    p = load_runnable(patch_id)
    net = compile_patch(p)
    ns = net.namespace()
    pots = net.pot_values()
    chans = net.channels()
    return {
        "id": p.id, "title": p.title, "figure": p.figure, "group": p.group,
        "section": p.section, "description": p.description, "equations": p.equations,
        "alpha_t": ns.alpha_t,
        "elements": [{"id": e.id, "type": e.type, "meaning": e.fields.get("meaning", "")}
                     for e in p.elements.values()],
        "pots": [{"name": k, "setting": pots[k], "meaning": v.meaning,
                  "expression": v.setting if isinstance(v.setting, str) else None}
                 for k, v in p.pots.items()],
        "parameters": [{"name": k, "value": f"{ns[k]:~g}", "meaning": v.meaning}
                       for k, v in p.parameters.items()],
        "channels": [{"name": c.name, "element": c.element, "unit": c.unit,
                      "per_volt": c.factor, "label": c.label} for c in chans.values()],
        "relays": p.relays, "amplifiers": p.amplifiers,
        "hardware_errors": dict(net.error_values()),
        "plot": p.plot, "checks": p.checks, "metrics": list(p.metrics),
    }
