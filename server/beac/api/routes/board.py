"""The patch board: a patch described as a circuit diagram for the console.

The console draws the running patch with the thesis's computing-element symbols and
lays it out with elkjs (served here from ``node_modules``: nothing comes from a CDN).
This route gives it what the drawing needs and the patch summary does not carry:
every element's wiring (one wire per input connection, with its gain and pot), the
relays' control links, the sub-circuit (include) each element came from, and the
patch's ``[teach]`` notes, ``[board]`` layout hints and ``[machine]`` drawing.
"""

from __future__ import annotations

import tomllib
from functools import lru_cache
from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse

from ...engine.compile import compile_patch
from ...engine.errors import BeacError, PatchError
from ...engine.patch import GROUND, Patch, library_path
from ...engine.scaling import number
from ..schemas import errors
from .patches import runnable

router = APIRouter(tags=["patches"])

NODE_MODULES = Path(__file__).resolve().parents[4] / "node_modules"
"""``npm ci`` at the top of the checkout installs elkjs here (package.json)."""

# the fields of an element that read a signal, besides its summing inputs
SIGNAL_FIELDS = ("from", "x", "y", "divisor", "energized", "released")
# fields shown on hover as they are written in the patch file
SHOWN_FIELDS = ("ic", "limit", "volts", "kind", "a", "b", "linear", "when", "scale")


@router.get("/vendor/elk.bundled.js", include_in_schema=False)
def elk_js() -> FileResponse:
    """elkjs from npm (``npm ci``): the board's layout engine, served from here."""
    path = NODE_MODULES / "elkjs" / "lib" / "elk.bundled.js"
    if not path.is_file():
        raise HTTPException(404, "elkjs is not installed: run 'npm ci' at the top of the "
                                 "checkout (make console does)")
    return FileResponse(path, media_type="text/javascript",
                        headers={"Cache-Control": "public, max-age=86400"})


def _raw(ref: str) -> dict[str, Any]:
    """The TOML of a library patch as written (the engine drops the board's own tables)."""
    try:
        return tomllib.loads(library_path(ref).read_text(encoding="utf-8"))
    except (PatchError, tomllib.TOMLDecodeError):
        return {}


def _groups(top: str) -> tuple[dict[str, dict[str, Any]], dict[str, str]]:
    """The includes as nested groups, and which group each source file's elements join.

    An element remembers the file it was written in; a file included twice (under two
    prefixes) would need the prefix too, which no library patch does.
    """
    groups: dict[str, dict[str, Any]] = {}
    by_file: dict[str, str] = {}

    def walk(ref: str, parent: str | None, depth: int) -> None:
        raw = _raw(ref)
        for name, spec in (raw.get("include") or {}).items():
            sub = spec.get("patch") if isinstance(spec, dict) else None
            if not isinstance(sub, str) or depth > 8:
                continue
            gid = f"{parent}/{name}" if parent else name
            meta = _raw(sub).get("patch", {})
            groups[gid] = {"id": gid, "name": name, "patch": sub, "parent": parent,
                           "title": meta.get("title", sub),
                           "figure": meta.get("figure", "")}
            by_file.setdefault(Path(sub).name + ".toml", gid)
            walk(sub, gid, depth + 1)
    walk(top, None, 0)
    return groups, by_file


def _gain(p: Patch, ns: Any, eid: str, etype: str, i: int, gain: Any) -> float | None:
    unit = "1/s" if etype == "integrator" else ""
    try:
        return number(gain, ns, unit, source=p.source, element=eid,
                      field=f"inputs[{i}].gain", dimensionless_as="")
    except BeacError:
        return None


def _shown(v: Any) -> Any:
    return v if isinstance(v, str | int | float | bool | dict) else str(v)


@lru_cache(maxsize=64)
def _board(patch_id: str) -> dict[str, Any]:
    p = runnable(patch_id)
    net = compile_patch(p)
    ns = net.namespace()
    pots = net.pot_values()
    groups, by_file = _groups(patch_id)
    elements: list[dict[str, Any]] = []
    wires: list[dict[str, Any]] = []
    controls: list[dict[str, Any]] = []
    grounds: list[dict[str, Any]] = []
    for e in p.elements.values():
        f = e.fields
        item: dict[str, Any] = {"id": e.id, "type": e.type, "meaning": f.get("meaning", ""),
                                "group": by_file.get(e.origin)}
        item.update({k: _shown(f[k]) for k in SHOWN_FIELDS if k in f})
        if e.type == "pot":
            item["pot"] = f["pot"]
        if e.type == "funcgen":
            item["points"] = len(f.get("points", []))
        elements.append(item)
        for i, inp in enumerate(f.get("inputs", [])):
            w = {"from": inp.source, "to": e.id, "port": f"in{i}", "pot": inp.pot,
                 "gain": _gain(p, ns, e.id, e.type, i, inp.gain)}
            (grounds if inp.source == GROUND else wires).append(w)
        for key in SIGNAL_FIELDS:
            if key in f:
                w = {"from": f[key], "to": e.id, "port": key, "pot": None, "gain": None}
                (grounds if f[key] == GROUND else wires).append(w)
        if e.type == "relay":
            controls.append({"from": f["driver"], "to": e.id, "kind": "driver"})
        if e.type == "switch":
            controls.append({"from": f["relay"], "to": e.id, "kind": "contact"})
        if "reset" in f:
            controls.append({"from": f["reset"]["relay"], "to": e.id, "kind": "ic",
                             "when": f["reset"].get("when", "energized")})
    raw = _raw(patch_id)
    return {
        "id": p.id, "title": p.title, "figure": p.figure, "description": p.description,
        "equations": p.equations, "elements": elements, "wires": wires, "grounds": grounds,
        "controls": controls, "groups": list(groups.values()),
        "pots": [{"name": k, "setting": pots[k], "meaning": v.meaning}
                 for k, v in p.pots.items()],
        "teach": raw.get("teach") or {}, "hints": raw.get("board") or {},
        "machine": raw.get("machine") or {},
    }


@router.get("/api/board/{patch_id}", responses=errors(404))
def board(patch_id: str) -> dict[str, Any]:
    """What the patch board draws: elements, wires with gains and pots, relay links,
    sub-circuits, teaching notes and layout hints."""
    return _board(patch_id)
