"""A run's report: settings, figures, Appendix V and the section 16 comparison.

:func:`build` gathers everything from one :class:`~beac.analysis.runs.RunResult`
into a :class:`Report`; :func:`to_html` writes it as one self-contained page
(figures as SVG, under 2 MB; or interactive, with plotly.js inlined), and
:func:`to_pdf` prints the same content, with the figures as SVG, through the
headless renderer.

The run's own numbers (``beac run --json``) are embedded in the page as JSON
(``<script id="beac-run" type="application/json">``) so a reader or a test can
check the tables against them.
"""

from __future__ import annotations

import html
import json
import math
import re
from dataclasses import dataclass, field
from typing import Any

import plotly.io as pio

from ..analysis import appendix5
from ..analysis.freepiston import CYCLES
from ..engine.errors import BeacError
from . import board as boardfig
from .figures import figure_has_data, run_figure, run_figure_names
from .render import Renderer, RendererUnavailable, renderer

# Section 16.1, as printed: (key, item, unit, Analog 1959, Pescara)
SECTION_16 = [
    ("frequency_cpm", "Frequency, cycles/min", "1/min", 600.0, 613.0),
    ("stroke_in", "Stroke, in", "in", 17.5, 17.5),
    ("engine_effective_stroke_in", "Engine effective stroke, in", "in", 9.74, 9.70),
    ("engine_clearance_in", "Engine clearance, in", "in", 1.10, 1.14),
    ("compressor_clearance_in", "Compressor clearance, in", "in", 2.33, 2.38),
    ("bounce_clearance_in", "Bounce clearance, in", "in", 2.54, 2.50),
    ("m_d", "Compressor air delivered, lb/side/cycle", "lb", 0.500, 0.380),
    ("ratio", "Ratio, engine/compressor air", "", 0.370, 0.516),
    ("air_fuel", "Air–fuel ratio", "", 22.7, 32.0),
    ("gas_rate", "Gas flow rate, lb/hr", "lb/hr", 36600.0, 29000.0),
    ("fuel_rate", "Fuel flow rate, lb/hr", "lb/hr", 589.0, 460.0),
    ("T_t", "Delivery temperature, °R", "degR", 1550.0, 1405.0),
    ("AHP", "Air horsepower", "hp", 1200.0, 1138.0),
    ("discrepancy_pct", "Work balance discrepancy, %", "%", 6.6, None),
]
GEOMETRY = {k for k, *_ in SECTION_16[:6]}


def num(v: Any, digits: int = 6) -> str:
    """How the report prints a number (the tests read it back the same way)."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | float):
        if not math.isfinite(v):
            return str(v)
        if v == 0 or not 1e-4 <= abs(v) < 1e9:
            return f"{v:.{digits}g}"
        decimals = max(0, digits - 1 - math.floor(math.log10(abs(v))))
        text = f"{v:.{decimals}f}"
        return text.rstrip("0").rstrip(".") if "." in text else text
    return str(v)


@dataclass
class Report:
    title: str
    patch: str
    run: dict[str, Any]
    figures: dict[str, Any]
    appendix: list[appendix5.Item] = field(default_factory=list)
    appendix_error: str = ""
    thesis: list[appendix5.Item] = field(default_factory=list)
    comparison: list[dict[str, Any]] = field(default_factory=list)
    reference: dict[str, Any] | None = None
    fit: dict[str, Any] | None = None
    """``beac fit`` to section 16's frequency, stroke and engine clearance."""
    meanings: dict[str, str] = field(default_factory=dict)
    """What each pot and parameter is, as the patch states it."""
    board: dict[str, Any] | None = None
    """The patch as the board draws it (:func:`beac.report.board.describe`)."""
    board_error: str = ""
    _board_figures: boardfig.BoardFigures | None = None

    def board_figures(self) -> boardfig.BoardFigures:
        """The patch board figures with this run's values, drawn once (headless Chromium)."""
        if self._board_figures is None:
            self._board_figures = (
                boardfig.figures(self.board, boardfig.values_of(self.run)) if self.board
                else boardfig.BoardFigures(missing=self.board_error))
        return self._board_figures


FIT_TARGETS = {"frequency_cpm": 600.0, "stroke_in": 17.5, "engine_clearance_in": 1.10}
FIT_VARY = {"fuel_energy": (35000.0, 60000.0), "P_b0": (200.0, 400.0), "P_t": (40.0, 100.0)}


def thesis_fit(run: Any) -> dict[str, Any] | None:
    """The settings of this machine that reproduce section 16's frequency, stroke and
    engine clearance (fuel energy, P_b0 and P_t varied), or None for another patch."""
    from ..analysis.fit import fit
    p = run.machine.patch
    if not all(n in p.parameters for n in FIT_VARY):
        return None
    r = fit(p.id, FIT_TARGETS, FIT_VARY, until_real=min(run.chunk.t1 / run.machine.alpha_t,
                                                         10.0))
    return r.to_json()


def build(run: Any, *, reference: bool = True, fit: bool = False) -> Report:
    """Everything a report shows, from one run; with ``fit`` also the settings that
    reproduce section 16 (about 40 more runs)."""
    data = run.to_json()
    figs = {name: run_figure(run, name) for name in run_figure_names(run)}
    rep = Report(title=data["title"], patch=data["patch"], run=data, figures=figs)
    p = run.machine.patch
    rep.meanings = {**{k: v.meaning for k, v in p.pots.items()},
                    **{k: v.meaning for k, v in p.parameters.items()}}
    try:
        rep.board = boardfig.describe(p)
    except BeacError as exc:
        rep.board_error = f"The patch board cannot be drawn for this patch: {exc.message}"
    if "free_piston" not in run.machine.patch.metrics:
        return rep
    try:
        rep.appendix = appendix5.from_run(run)
    except (ValueError, KeyError) as exc:
        rep.appendix_error = f"Appendix V cannot be worked out from this run: {exc}"
    rep.thesis = appendix5.thesis_items()
    if reference:
        from ..analysis.reference import reference_for

        ref, d = reference_for(run.machine, data["until_real_s"], rtol=1e-9)
        rep.reference = ref.metrics(d)
    if fit:
        rep.fit = thesis_fit(run)
    metrics = data["metrics"]
    if isinstance(metrics.get("free_piston"), dict):
        metrics = metrics["free_piston"]
    av = {it.key: it.value for it in rep.appendix}
    fitted = (rep.fit or {}).get("metrics", {})
    for key, name, unit, analog, pescara in SECTION_16:
        this = metrics.get(key) if key in GEOMETRY else av.get(key)
        ref_v = rep.reference.get(key) if (rep.reference and key in GEOMETRY) else None
        # a percentage is compared in percentage points, not in a percentage of it
        diff = _points if unit == "%" else _pct
        rep.comparison.append({
            "key": key, "item": name, "unit": unit, "analog_1959": analog, "pescara": pescara,
            "this_run": this, "reference": ref_v,
            "fit": fitted.get(key) if key in GEOMETRY else None,
            "vs_1959_pct": diff(this, analog), "vs_pescara_pct": diff(this, pescara),
            "vs_reference": (None if this is None or ref_v is None else this - ref_v),
        })
    return rep


def _points(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a - b


def _pct(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or b == 0:
        return None
    return 100.0 * (a - b) / b


# --- HTML ----------------------------------------------------------------------------------

CSS = """
body { font-family: 'DejaVu Sans', Arial, sans-serif; margin: 2em auto; max-width: 60em;
       color: #1b1b1b; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { font-size: 1.25em; margin-top: 1.6em;
     border-bottom: 1px solid #999; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; width: 100%; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.5em; vertical-align: top; }
th { background: #eee; text-align: left; } td.n { text-align: right; white-space: nowrap;
     font-variant-numeric: tabular-nums; }
tr.differs td { background: #fff4e0; }
.figure { page-break-inside: avoid; margin: 1em 0; } .figure svg { max-width: 100%;
          height: auto; }
.note { color: #444; font-size: 0.9em; }
.figure.board { overflow-x: auto; } .figure.board.wide svg { max-width: none; }
.caption { font-size: 0.9em; margin: 0.2em 0 0; }
.figure.board .tile { display: none; }
@page board { size: landscape; margin: 10mm; }
@media print { .boards { page: board; } .figure.board { overflow: visible; }
               .figure.board svg { max-width: 100%; max-height: 165mm; width: auto;
                                   height: auto; }
               .figure.board.tiled > svg { display: none; }
               .figure.board .tile { display: block; page-break-inside: avoid; } }
@media print { body { margin: 0; max-width: none; } h2 { page-break-after: avoid; }
               table { page-break-inside: auto; } tr { page-break-inside: avoid; } }
"""


def _e(v: Any) -> str:
    return html.escape(str(v))


def _table(head: list[str], rows: list[list[Any]], classes: list[str] | None = None,
           numeric: set[int] | None = None) -> str:
    numeric = numeric or set()
    out = ["<table><thead><tr>", *(f"<th>{_e(h)}</th>" for h in head), "</tr></thead><tbody>"]
    for i, row in enumerate(rows):
        cls = f' class="{classes[i]}"' if classes and classes[i] else ""
        cells = "".join(f'<td class="n">{_e(c)}</td>' if j in numeric else f"<td>{_e(c)}</td>"
                        for j, c in enumerate(row))
        out.append(f"<tr{cls}>{cells}</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _unit(u: str) -> str:
    return {"dimensionless": "", "degR": "°R", "ft*lbf": "ft·lb", "1/min": "cycles/min",
            "percent": "%", "lb/hr": "lb/hr"}.get(u, u)


def _settings_html(run: dict[str, Any], meanings: dict[str, str] | None = None) -> str:
    st = run["settings"]
    mean = meanings or {}
    parts = ["<h2>Settings</h2>"]
    parts.append(_table(["pot", "setting", "meaning"],
                        [[k, f"{v:.4f}", mean.get(k, "")] for k, v in st["pots"].items()],
                        numeric={1}))
    parts.append(_table(["parameter", "value", "meaning"],
                        [[k, v, mean.get(k, "")] for k, v in st["parameters"].items()]))
    errs = st["hardware_errors"]
    if errs:
        rows = [[eid, ", ".join(f"{k} = {v:g}" for k, v in f.items())] for eid, f in errs.items()]
        parts.append("<p>Hardware errors used:</p>" + _table(["element", "error"], rows))
    else:
        parts.append("<p>Hardware errors used: none (ideal computing elements).</p>")
    parts.append(
        f"<p>Run: {num(run['until_computer_s'])} s of computer time = "
        f"{num(run['until_real_s'])} s of the real machine (α_t = {num(run['alpha_t'])}); "
        f"status {_e(run['status'])}; {run['events']} switching events located; "
        f"{_e(run['solver'].get('steps', ''))} steps.</p>")
    return "".join(parts)


def _metrics_html(run: dict[str, Any]) -> str:
    rows = []

    def cell(v: Any) -> str:
        if isinstance(v, list):
            return ", ".join(num(x) for x in v) or "—"
        return v if isinstance(v, str) else num(v)

    for name, vals in run["metrics"].items():
        if isinstance(vals, dict):
            rows += [[f"{name}: {k}", cell(v)] for k, v in vals.items()]
        else:
            rows.append([name, cell(vals)])
    return ("<h2>Every metric of the run</h2><p class='note'>As <code>beac run --json</code> "
            "gives them, to full precision.</p>"
            + _table(["quantity", "value"], rows, numeric={1}))


LABELS = {"frequency_cpm": ("frequency", "cycles/min", 4),
          "stroke_in": ("stroke", "in", 4),
          "engine_clearance_in": ("engine clearance", "in", 3),
          "compressor_clearance_in": ("compressor clearance", "in", 3),
          "bounce_clearance_in": ("bounce clearance", "in", 3),
          "engine_effective_stroke_in": ("engine effective stroke", "in", 3),
          "peak_engine_pressure_psia": ("peak engine pressure", "psia", 4)}
STATE_WORDS = {
    "steady": "runs steadily: the last cycles repeat",
    "overloaded": "is OVERLOADED: amplifiers clipped in the cycles analysed, so the figures "
                  "are the clipped computer's, not the machine's (rescale with beac scale)",
    "runaway": "ran away: the run halted with a piston at a head",
    "decaying": "is decaying: the stroke shrinks cycle after cycle",
    "transient": "has not settled by the end of the run"}


def _summary_html(rep: Report) -> str:
    """The result first: the machine's state and figures, and what overloaded when."""
    m = rep.run["metrics"]
    if isinstance(m.get("free_piston"), dict):
        m = m["free_piston"]
    if "state" not in m:
        return ""
    parts = [f"<h2>Result</h2><p>The machine {_e(STATE_WORDS.get(m['state'], m['state']))}"
             f" ({_e(m.get('cycles'))} cycles in {num(rep.run['until_real_s'], 3)} s of the "
             "real machine).</p>" + _too_short_note(rep.run)]
    rows = []
    for key, (label, unit, digits) in LABELS.items():
        if m.get(key) is None:
            continue
        row = [f"{label}, {unit}", num(m[key], digits)]
        ref = rep.reference.get(key) if rep.reference else None
        row.append(num(ref, digits))
        printed = next((c for c in rep.comparison if c["key"] == key), None)
        row += [num(printed["analog_1959"], 4) if printed else "—",
                num(printed["pescara"], 4) if printed else "—"]
        rows.append(row)
    parts.append(_table(["", "this run", "digital reference", "Analog 1959 (section 16)",
                         "Pescara"], rows, numeric={1, 2, 3, 4}))
    over = m.get("overloads_in_cycles") or {}
    if over:
        items = "; ".join(f"{a}: {num(v['peak_v'], 3)} V" + (", clipped at 51 V"
                                                             if v.get("clipped") else "")
                          + f", from t = {num(v['first_real_s'], 4)} s"
                          for a, v in over.items())
        parts.append(f"<p><b>Overloaded in the cycles analysed:</b> {_e(items)}.</p>")
    elif m.get("overloads_real_s"):
        times = ", ".join(f"{num(t, 3)} s" for t in m["overloads_real_s"])
        parts.append("<p>No amplifier overloaded in the cycles analysed; lamps lit in the "
                     f"start-up transient only (real time {_e(times)}).</p>")
    else:
        parts.append("<p>No amplifier overloaded.</p>")
    if rep.fit:
        fs = rep.fit
        vals = ", ".join(f"{k} = {num(v, 5)} {fs['units'].get(k, '')}"
                         for k, v in fs["settings"].items())
        parts.append(f"<p>Section 16's 600 cycles/min, 17.5 in stroke and 1.10 in engine "
                     f"clearance are reached by this machine at {_e(vals)} (beac fit); see "
                     "the comparison below for what that leaves over.</p>")
    return "".join(parts)


def _too_short_note(run: dict[str, Any]) -> str:
    """A word when a free-piston run is too short for its state to mean anything: with
    fewer cycles than the state compares, "decaying" or "transient" says nothing of the
    engine, only of the run's length."""
    fp = run["metrics"].get("free_piston")
    if not isinstance(fp, dict):
        fp = run["metrics"] if "cycles" in run["metrics"] else None
    if fp is None:
        return ""
    cycles = fp.get("cycles") or 0
    if cycles > CYCLES:
        return ""
    return (f"<p class='note'><strong>Too short to tell:</strong> this run holds {cycles} "
            f"complete cycle{'s' if cycles != 1 else ''}, and the machine's state (steady, "
            f"decaying, …) compares the last {CYCLES}; its state "
            f"“{_e(fp.get('state', ''))}” describes the run's length, not the engine. Run the "
            "machine longer (OPERATE for longer before the report) to see it settle.</p>")


def _appendix_html(rep: Report) -> str:
    if rep.appendix_error:
        return f"<h2>Appendix V from this run</h2><p>{_e(rep.appendix_error)}</p>"
    if not rep.appendix:
        return ""
    rows = [[it.number, it.name, num(it.value, 5), _unit(it.unit), it.equation, it.inputs]
            for it in rep.appendix]
    return ("<h2>Appendix V from this run</h2><p class='note'>Per side and per cycle unless "
            "stated; rates for both sides. Air properties from CoolProp (ideal-gas air). "
            "Heat and work as positive magnitudes.</p>"
            + _table(["item", "quantity", "value", "unit", "eq.", "inputs"], rows,
                     numeric={2}))


def _comparison_html(rep: Report) -> str:
    if not rep.comparison:
        return ""
    fit = rep.fit is not None

    def delta(v: float | None, unit: str) -> str:
        if v is None:
            return "—"
        return f"{v:+.1f} points" if unit == "%" else f"{v:+.1f} %"

    rows = []
    for c in rep.comparison:
        row = [c["item"], num(c["analog_1959"], 4), num(c["pescara"], 4),
               num(c["this_run"], 4), num(c["reference"], 4)]
        if fit:
            row.append(num(c["fit"], 4))
        row += [delta(c["vs_1959_pct"], c["unit"]), delta(c["vs_pescara_pct"], c["unit"]),
                "—" if c["vs_reference"] is None else f"{c['vs_reference']:.1e}"]
        rows.append(row)
    head = ["item", "Analog 1959", "Pescara", "this run", "digital reference"]
    head += (["fitted to section 16"] if fit else [])
    head += ["this run vs 1959", "this run vs Pescara", "run − reference"]
    note = ("<p class='note'>Analog 1959 and Pescara as printed in section 16.1; the digital "
            "reference integrates the same machine with solve_ivp (geometry only).")
    if fit:
        fs = rep.fit or {}
        vals = ", ".join(f"{k} = {num(v, 5)} {fs['units'].get(k, '')}"
                         for k, v in fs["settings"].items())
        note += (f" The fitted column is this machine at the settings that reproduce "
                 f"section 16's frequency, stroke and engine clearance ({_e(vals)}; beac fit, "
                 f"{fs['evaluations']} runs); its other clearances were not fitted.")
    return ("<h2>Beside section 16</h2>" + note + "</p>"
            + _table(head, rows, numeric=set(range(1, len(head)))))


def _thesis_html(rep: Report) -> str:
    if not rep.thesis:
        return ""
    rows = [[it.number, it.name, it.inputs, num(it.printed, 6), num(it.value, 5),
             _unit(it.unit), it.reason if it.differs else ""] for it in rep.thesis]
    cls = ["differs" if it.differs else "" for it in rep.thesis]
    return ("<h2>Appendix V as printed, recomputed from its own inputs</h2><p class='note'>"
            "Each item from the inputs the thesis prints for it; where the recomputed value "
            "differs from the print by more than the print's rounding, the reason is given."
            "</p>" + _table(["item", "quantity", "inputs", "printed", "recomputed", "unit",
                             "reason"], rows, cls, numeric={3, 4}))


def _board_html(rep: Report) -> str:
    """The patch board at the end of the run: the console's drawing, static."""
    figs = rep.board_figures()
    parts = ['<section class="boards"><h2>Patch board</h2>']
    if not figs.figures:
        return "".join(parts) + f"<p class='note'>{_e(figs.missing)}</p></section>"
    run = rep.run
    lamps = run.get("lamps") or {}
    over = (", ".join(f"{a} (lamp lit at t = {num(t, 4)} s of computer time)"
                      for a, t in lamps.items())
            if lamps else "none")
    parts.append(
        "<p class='note'>The patch as the console's board draws it, at the end of the run "
        f"(t = {num(run['until_computer_s'])} s of computer time): under each amplifier "
        "its output in volts, under each pot its setting; the relays' contacts as they "
        f"stand at the end.  Drawn red: the amplifiers that overloaded in the run: {_e(over)}."
        "</p>")
    n = len(figs.figures)
    for i, f in enumerate(figs.figures):
        letter = chr(ord("a") + i) if n > 1 else ""
        if f.get("opened"):
            what = f"the sub-circuit “{f.get('opened_title') or f['opened']}” drawn open"
        elif f.get("folded"):
            what = "the whole patch, its sub-circuits folded as the console first shows it"
        else:
            what = "the whole patch"
        name = f"Patch board{' ' + letter if letter else ''}"
        tiles = _print_tiles(f["svg"], f"board-fig-{i}", f["width"], f["height"], name)
        # on screen a board fits the page's width, unless that would shrink it below what
        # can be read: then it keeps its size and scrolls
        cls = " wide" if f["width"] * PRINT_SCALE > PRINT_PX[0] else ""
        cls += " tiled" if tiles else ""
        parts.append(f'<div class="figure board{cls}" id="board-{i}">'
                     f"{f['svg']}{tiles}<p class='caption'>{_e(name)}: {_e(what)}.</p></div>")
    parts.append("</section>")
    return "".join(parts)


PRINT_PX = (960.0, 700.0)
"""What a landscape page holds of a figure, in CSS px (its margins and caption left)."""
PRINT_SCALE = 0.68
"""The smallest a board figure is printed: its 12 px labels at 6 pt."""
TILE_OVERLAP_PX = 40.0


def _print_tiles(svg: str, fid: str, w: float, h: float, name: str) -> str:
    """A board too large for a page at PRINT_SCALE, printed in parts: copies of the SVG,
    each showing one part of it (its viewBox), with a little overlap; none if it fits."""
    cols = math.ceil(w * PRINT_SCALE / PRINT_PX[0])
    rows = math.ceil(h * PRINT_SCALE / PRINT_PX[1])
    if cols * rows <= 1:
        return ""
    tw, th = w / cols, h / rows
    scale = min(1.0, PRINT_PX[0] / tw, PRINT_PX[1] / th)      # each part as large as fits
    head, body = svg.split(">", 1)
    half = TILE_OVERLAP_PX / 2
    out = []
    for r in range(rows):
        for c in range(cols):
            x0, y0 = max(0.0, c * tw - half), max(0.0, r * th - half)
            x1, y1 = min(w, (c + 1) * tw + half), min(h, (r + 1) * th + half)
            tid = f"{fid}-part{r * cols + c + 1}"
            box = f"{x0:.0f} {y0:.0f} {x1 - x0:.0f} {y1 - y0:.0f}"
            top = re.sub(r'\bviewBox="[^"]*"', f'viewBox="{box}"', head)
            top = re.sub(r'\bwidth="[^"]*"', f'width="{x1 - x0:.0f}"', top)
            top = re.sub(r'\bheight="[^"]*"', f'height="{y1 - y0:.0f}"', top)
            top += f' style="width: {(x1 - x0) * scale:.0f}px; height: auto"'
            where = (f"{'left' if c == 0 else 'right' if c == cols - 1 else 'middle'}"
                     if rows == 1 else f"row {r + 1} of {rows}, column {c + 1} of {cols}")
            out.append(f'<div class="tile">{(top + ">" + body).replace(fid, tid)}'
                       f"<p class='caption'>{_e(name)}, part {r * cols + c + 1} of "
                       f"{rows * cols} ({where}).</p></div>")
    return "".join(out)


def _figures_html(rep: Report, svgs: dict[str, str] | None) -> str:
    parts = ["<h2>Figures</h2>"]
    first = True
    for name, fig in rep.figures.items():
        parts.append(f'<div class="figure" id="fig-{_e(name)}">')
        if svgs is not None:
            svg = svgs[name]
            parts.append(svg[svg.find("<svg"):] if "<svg" in svg else svg)
        else:
            parts.append(pio.to_html(_decimated(fig), full_html=False, include_plotlyjs=first,
                                     config={"displaylogo": False}))
            first = False
        parts.append("</div>")
    return "".join(parts)


HTML_POINTS = 2500
"""Points per trace in the HTML report's interactive figures: a screen shows no more, and
the page stays small (the PDF's vector figures keep every point)."""


def _decimated(fig: Any) -> Any:
    """A copy of the figure with every long trace thinned to about HTML_POINTS points."""
    import plotly.graph_objects as go

    out = go.Figure(fig)
    for tr in out.data:
        n = 0 if tr.x is None else len(tr.x)
        # marks (vertical strokes separated by gaps) are kept whole
        if n > HTML_POINTS and tr.y is not None and len(tr.y) == n and tr.hoverinfo != "skip":
            step = math.ceil(n / HTML_POINTS)
            tr.x = tr.x[::step]
            tr.y = tr.y[::step]
    return out


def _page(rep: Report, svgs: dict[str, str] | None) -> str:
    payload = {"run": rep.run, "appendix_v": appendix5.as_dict(rep.appendix),
               "comparison": rep.comparison, "reference": rep.reference,
               "thesis_appendix_v": [it.to_dict() for it in rep.thesis]}
    blob = json.dumps(payload, default=str).replace("</", "<\\/")
    body = [f"<h1>{_e(rep.title)}</h1>",
            f"<p class='note'>BEAC console report of patch <code>{_e(rep.patch)}</code>.</p>",
            _summary_html(rep), _comparison_html(rep), _figures_html(rep, svgs),
            _board_html(rep),
            _appendix_html(rep), _thesis_html(rep), _metrics_html(rep.run),
            _settings_html(rep.run, rep.meanings)]
    return ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            f"<title>{_e(rep.title)}: BEAC console report</title><style>{CSS}</style></head>"
            f"<body>{''.join(body)}<script id='beac-run' type='application/json'>{blob}"
            "</script></body></html>")


HTML_LIMIT_BYTES = 2_000_000
"""What a report page may weigh: small enough to mail to a class."""


def to_html(rep: Report, r: Renderer | None = None, *, interactive: bool = False) -> str:
    """The report as one self-contained HTML page, with nothing to fetch.

    By default its figures are vector graphics (SVG, thinned to what a screen shows), so
    the page stays well under HTML_LIMIT_BYTES; plotly.js alone weighs more than twice
    that.  ``interactive=True`` inlines plotly.js once instead (zoom and hover, about
    5 MB), as does a machine without Chromium to draw the SVG."""
    if not interactive:
        try:
            return _page(rep, _svgs(rep, r or renderer(), thin=True))
        except RendererUnavailable:
            pass
    return _page(rep, None)


def _svgs(rep: Report, r: Renderer, *, thin: bool) -> dict[str, str]:
    svgs = {name: r.figure(_decimated(fig) if thin else fig, "svg").decode("utf-8")
            for name, fig in rep.figures.items() if figure_has_data(fig)}
    for name in rep.figures:
        svgs.setdefault(name, "<p>(no data)</p>")
    return svgs


def to_pdf(rep: Report, r: Renderer | None = None) -> bytes:
    """The same content as a PDF, figures as vector graphics."""
    r = r or renderer()
    return r.html_to_pdf(_page(rep, _svgs(rep, r, thin=False)))
