"""The patch library: the list, and one patch described for a console."""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import Any, TypeVar

from fastapi import APIRouter, HTTPException

from ...engine.compile import compile_patch
from ...engine.errors import PatchError
from ...engine.patch import Patch, list_patches, load_runnable
from ..schemas import errors

router = APIRouter(tags=["patches"])
T = TypeVar("T")


def runnable(patch_id: str) -> Patch:
    """load_runnable, with an unknown or non-runnable id as 404."""
    return _found(load_runnable, patch_id)


def _found(load: Callable[[str], T], patch_id: str) -> T:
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


@router.get("/api/patches/{patch_id}", responses=errors(404))
def patch_detail(patch_id: str) -> dict[str, Any]:
    return _found(_detail, patch_id)


@lru_cache(maxsize=256)
def _detail(patch_id: str) -> dict[str, Any]:
    """One library patch described (kept: a patch costs about 30 ms to compile, and a
    class opening the console asks for the same one at once; the library is read-only
    while the server runs, as for the list)."""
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
