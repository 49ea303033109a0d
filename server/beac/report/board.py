"""The patch board: a patch described as a circuit diagram, and drawn as a report's figure.

:func:`describe` gives what the console's board panel draws (``GET /api/board/{id}``)
and the patch summary does not carry: every element's wiring (one wire per input
connection, with its gain and pot), the relays' control links, the sub-circuit (include)
each element came from, and the patch's ``[teach]`` notes, ``[board]`` layout hints and
``[machine]`` drawing.

:func:`figures` draws a board as a static figure with the console's own code: the page
``web/board-figure.html`` lays the board out with elkjs (``node_modules``, as the server
serves it) and draws it with ``web/js/board-draw.js``, as the board panel does, with the
values of one moment written on it (each amplifier's volts, each pot's setting, the lamps
lit, the relays' contacts).  Debian's headless Chromium (``BEAC_CHROMIUM`` or one on
PATH, as for the other figures) runs a copy of the page with the board, the values and
elkjs written into it, from files (``--allow-file-access-from-files``, ``--dump-dom``
once the page's virtual time has run out), so nothing is served and no node runs; the
page gives back the SVGs, self-contained (the console's board styles inside each).
Without Chromium, elkjs or the page, :func:`figures` says what is missing instead of
drawing.
"""

from __future__ import annotations

import html
import json
import os
import re
import subprocess
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..engine.compile import compile_patch
from ..engine.errors import BeacError, PatchError
from ..engine.patch import GROUND, Patch, library_path
from ..engine.scaling import number
from .render import find_chromium

ROOT = Path(__file__).resolve().parents[3]
NODE_MODULES = ROOT / "node_modules"
"""``npm ci`` at the top of the checkout installs elkjs here (package.json)."""
ELK_JS = NODE_MODULES / "elkjs" / "lib" / "elk.bundled.js"

FIGURE_TIMEOUT_S = 60.0
"""Wall-clock limit of the Chromium that draws a report's board figures."""
VIRTUAL_TIME_MS = 60_000
"""The page's own time budget: its timers run at once, the dump follows when it is idle."""

# the fields of an element that read a signal, besides its summing inputs
SIGNAL_FIELDS = ("from", "x", "y", "divisor", "energized", "released")
# fields shown on hover as they are written in the patch file
SHOWN_FIELDS = ("ic", "limit", "volts", "kind", "a", "b", "linear", "when", "scale")


def web_dir() -> Path:
    """The console's files, as the server finds them (``BEAC_WEB_DIR`` or ``web/``)."""
    return Path(os.environ.get("BEAC_WEB_DIR") or ROOT / "web")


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


def describe(p: Patch) -> dict[str, Any]:
    """What the board draws of patch ``p``: elements, wires with gains and pots, relay
    links, sub-circuits (from the library's files), teaching notes and layout hints."""
    patch_id = p.id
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




# --- the board as a figure ----------------------------------------------------------------

def values_of(run: dict[str, Any]) -> dict[str, Any]:
    """The values a board figure shows of a run (``RunResult.to_json()``): each element's
    volts and each relay's state at its end, every lamp that lit in it, the pots' settings."""
    final = run.get("final", {})
    return {"volts": final.get("volts", {}), "relays": final.get("relays", {}),
            "lamps": run.get("lamps", {}), "pots": run.get("settings", {}).get("pots", {})}


@dataclass
class BoardFigures:
    """The board's figures (SVG text and what each shows), or why there are none."""

    figures: list[dict[str, Any]] = field(default_factory=list)
    missing: str = ""


def _unavailable(why: str) -> BoardFigures:
    return BoardFigures(missing=f"The patch board is not drawn here: {why}.")


def figures(board: dict[str, Any], values: dict[str, Any], *,
            timeout: float = FIGURE_TIMEOUT_S) -> BoardFigures:
    """The board drawn as the console draws it, static, with ``values`` written on it: the
    first figure folded as the patch's ``[board]`` hints say, then one per folded
    sub-circuit drawn open.  Never raises for a missing tool: ``missing`` says what."""
    page = web_dir() / "board-figure.html"
    if not page.is_file():
        return _unavailable(f"the console's page {page.name} is not installed")
    if not ELK_JS.is_file():
        return _unavailable("its layout engine, elkjs, is not installed (run 'npm ci' at "
                            "the top of the checkout; make console does)")
    chromium = find_chromium()
    if chromium is None:
        env = os.environ.get("BEAC_CHROMIUM")
        where = f"BEAC_CHROMIUM={env} is not an executable" if env else "no chromium on PATH"
        return _unavailable(f"drawing it needs Chromium ({where}): install Debian's "
                            "chromium or set BEAC_CHROMIUM")
    # a copy of the page with its input in it: elkjs, the board and the values are part
    # of the page as it loads, so the dump (after the page's own time has run out) never
    # comes before they are there
    blob = json.dumps({"board": board, "values": values}).replace("<", "\\u003c")
    text = page.read_text(encoding="utf-8").replace(
        "<head>", f'<head>\n<base href="{web_dir().as_uri()}/">', 1).replace(
        "<!-- board-input -->",
        f'<script src="{ELK_JS.as_uri()}"></script>\n'
        f'<script id="board-input" type="application/json">{blob}</script>', 1)
    answer = _unavailable("Chromium did not draw it")
    with tempfile.TemporaryDirectory(prefix="beac-board-") as tmp:
        src = Path(tmp) / page.name
        src.write_text(text, encoding="utf-8")
        for attempt in range(2):          # once more if the page had not answered
            cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu",
                   "--disable-background-networking", "--disable-extensions", "--no-first-run",
                   "--disable-component-update", "--disable-sync",
                   # the page is a file and loads the console's modules from files
                   "--allow-file-access-from-files", f"--user-data-dir={tmp}/profile{attempt}",
                   f"--virtual-time-budget={VIRTUAL_TIME_MS}", "--dump-dom", src.as_uri()]
            try:
                proc = subprocess.run(cmd, capture_output=True, timeout=timeout, check=False)
            except subprocess.TimeoutExpired:
                return _unavailable(f"Chromium took more than {timeout:g} s to draw it")
            except OSError as exc:
                return _unavailable(f"Chromium would not start ({exc.strerror})")
            answer = _parse(proc.stdout.decode("utf-8", errors="replace"),
                            proc.stderr.decode(errors="replace"))
            if answer.figures or "its page failed" in answer.missing:
                break
    return answer


def _parse(dom: str, stderr: str) -> BoardFigures:
    m = re.search(r'<textarea id="out"[^>]*>(.*?)</textarea>', dom, re.S)
    answer: dict[str, Any] = {}
    if m and m.group(1).strip():
        try:
            answer = json.loads(html.unescape(m.group(1)))
        except ValueError:
            answer = {}
    if answer.get("figures"):
        return BoardFigures(figures=answer["figures"])
    if answer.get("error"):
        return _unavailable(f"its page failed: {answer['error']}")
    tail = " | ".join(stderr.strip().splitlines()[-2:]) or "no answer from the page"
    return _unavailable(f"Chromium did not draw it ({tail})")
