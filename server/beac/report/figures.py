"""Plotly figures of a run: the x-y plotter and the time recorder, on paper.

One set of builders serves the reports, the REST plot endpoints and the
console's export buttons.  As on the console, a channel is drawn in volts of
its physical quantity's own sign (A1 carries −P_E; the plotter shows +P_E),
with the physical scale on the opposite axis (top and right), so a figure
reads both as the BEAC's paper and as the engine's indicator diagram.

Builders take plain arrays (:class:`Series`), so the console's own trace
buffers can be drawn by the same code as a stored run.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import plotly.graph_objects as go

from ..analysis.freepiston import last_cycles_window

MAX_POINTS = 20000
"""Points per trace drawn; denser traces are thinned by a stride."""

INK = "#1f3b73"
PAPER_FONT = dict(family="DejaVu Sans, Arial, sans-serif", size=14)


@dataclass(frozen=True)
class Series:
    """One channel's samples, in volts, with what a volt means."""

    name: str
    label: str
    unit: str
    per_volt: float          # physical units per volt (positive)
    volts: np.ndarray

    @property
    def title(self) -> str:
        return f"{self.label} [V]"

    @property
    def physical_title(self) -> str:
        return f"{self.label} [{self.unit}]" if self.unit not in ("", "V") else self.label


def series_from_run(run: Any, name: str, sel: slice | np.ndarray | None = None) -> Series:
    """A channel of a run as the plotter draws it."""
    m = run.machine
    if name not in m.channels:
        raise KeyError(name)
    c = m.channels[name]
    phys = run.channel(name)
    if sel is not None:
        phys = phys[sel]
    per = abs(c.factor) or 1.0
    return Series(name, c.label, c.unit, per, np.asarray(phys, dtype=float) / per)


def _thin(n: int) -> slice:
    return slice(None, None, max(1, int(np.ceil(n / MAX_POINTS))))


def _range(v: np.ndarray) -> list[float]:
    v = v[np.isfinite(v)]
    if v.size == 0:
        return [-1.0, 1.0]
    lo, hi = float(v.min()), float(v.max())
    pad = 0.04 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.1
    return [lo - pad, hi + pad]


def _layout(title: str, width: int, height: int) -> dict[str, Any]:
    return dict(title=dict(text=title, x=0.5, y=0.98, yanchor="top", font=dict(size=18)),
                width=width, height=height, font=PAPER_FONT, paper_bgcolor="white",
                plot_bgcolor="#fbfaf5", margin=dict(l=80, r=80, t=120, b=70),
                showlegend=False)


def _grid() -> dict[str, Any]:
    return dict(showgrid=True, gridcolor="#d9d4c3", zeroline=True, zerolinecolor="#b8b19a",
                linecolor="#555", mirror=False, ticks="outside")


def xy_figure(x: Series, y: Series, *, title: str = "", check: Series | None = None,
              check_x: Series | None = None, width: int = 900, height: int = 650) -> go.Figure:
    """An x-y plotter sheet: y against x in volts, physical scales opposite."""
    s = _thin(len(x.volts))
    fig = go.Figure()
    fig.add_trace(go.Scatter(x=x.volts[s], y=y.volts[s], mode="lines", name=y.name,
                             line=dict(color=INK, width=1.6)))
    if check is not None and check_x is not None:
        fig.add_trace(go.Scatter(x=check_x.volts, y=check.volts, mode="markers",
                                 name="check", marker=dict(color="#c0392b", size=6)))
    xr, yr = _range(x.volts), _range(y.volts)
    fig.update_layout(**_layout(title or f"{y.label} against {x.label}", width, height))
    fig.update_layout(
        xaxis=dict(title=dict(text=x.title), range=xr, **_grid()),
        yaxis=dict(title=dict(text=y.title), range=yr, **_grid()),
        xaxis2=dict(title=dict(text=x.physical_title), overlaying="x", side="top",
                    range=[v * x.per_volt for v in xr], showgrid=False, ticks="outside"),
        yaxis2=dict(title=dict(text=y.physical_title), overlaying="y", side="right",
                    range=[v * y.per_volt for v in yr], showgrid=False, ticks="outside"),
    )
    # invisible traces pin the physical axes
    fig.add_trace(go.Scatter(x=[xr[0] * x.per_volt], y=[yr[0] * y.per_volt], xaxis="x2",
                             yaxis="y2", mode="markers", marker=dict(opacity=0),
                             hoverinfo="skip"))
    return fig


def time_figure(t: np.ndarray, channels: Sequence[Series], *, title: str = "",
                xlabel: str = "computer time [s]", marks: Sequence[float] = (),
                width: int = 1100, height: int = 650) -> go.Figure:
    """A time-recorder strip: one pen per channel, stacked, in volts."""
    n = max(len(channels), 1)
    s = _thin(len(t))
    fig = go.Figure()
    gap = 0.06
    h = (1.0 - gap * (n - 1)) / n
    layout: dict[str, Any] = _layout(title or "time recorder", width, max(height, 180 * n))
    for i, ch in enumerate(channels):
        axis = "" if i == 0 else str(i + 1)
        fig.add_trace(go.Scatter(x=t[s], y=ch.volts[s], mode="lines", name=ch.name,
                                 line=dict(color=INK, width=1.3), xaxis=f"x{axis}",
                                 yaxis=f"y{axis}"))
        top = 1.0 - i * (h + gap)
        unit = f"  (1 V = {ch.per_volt:.4g} {ch.unit})" if ch.unit not in ("", "V") else ""
        layout[f"yaxis{axis}"] = dict(
            domain=[max(0.0, top - h), min(1.0, top)], range=_range(ch.volts),
            title=dict(text=f"{ch.label} [V]{unit}", font=dict(size=12)), **_grid())
        layout[f"xaxis{axis}"] = dict(anchor=f"y{axis}", matches="x" if i else None,
                                      showticklabels=i == n - 1, **_grid(),
                                      title=dict(text=xlabel if i == n - 1 else ""))
    if len(marks):
        # relay switchings: one dotted trace of vertical strokes on the bottom pen
        last = channels[-1].volts if channels else np.zeros(1)
        lo, hi = _range(last)
        xs = np.repeat(np.asarray(marks[:2000], dtype=float), 3)
        ys = np.tile([lo, hi, np.nan], len(xs) // 3)
        xs[2::3] = np.nan
        axis = "" if n == 1 else str(n)
        fig.add_trace(go.Scatter(x=xs, y=ys, mode="lines", name="relay switchings",
                                 line=dict(color="#c0392b", width=0.7, dash="dot"),
                                 xaxis=f"x{axis}", yaxis=f"y{axis}", hoverinfo="skip"))
    fig.update_layout(**layout)
    return fig


# --- the figures of a run ----------------------------------------------------------------

RECORDER_CYCLES = 4
"""Cycles the recorder of a free-piston run shows."""


def pair_name(x: str, y: str) -> str:
    return f"{y}-{x}"


THESIS_FIGURES = {("x", "P_E"): "Fig. 28: engine pressure against displacement",
                  ("y", "P_C"): "Fig. 29: compressor pressure against displacement",
                  ("z", "P_b"): "Fig. 30: bounce pressure against displacement"}


def run_figure_names(run: Any) -> list[str]:
    plot = run.machine.patch.plot
    names = [pair_name(x, y) for x, y in plot.get("pairs", [plot.get("xy")] if plot.get("xy")
                                                   else [])]
    return [*dict.fromkeys(names), "recorder"]


def run_figure(run: Any, name: str, *, width: int | None = None,
               height: int | None = None) -> go.Figure:
    """A named figure of a run: ``recorder``, or ``Y-X`` for any two channels."""
    m = run.machine
    chans = m.channels
    size = {k: v for k, v in (("width", width), ("height", height)) if v}
    if name == "recorder":
        names = [c for c in m.patch.plot.get("recorder", list(chans)[:4]) if c in chans]
        t = run.times
        marks = [e.t for e in run.chunk.events if e.kind == "relay"]
        title = f"{m.patch.title}: time recorder"
        win = (last_cycles_window(run.chunk.events, RECORDER_CYCLES)
               if "free_piston" in m.patch.metrics else None)
        if win is not None:
            # the last few cycles, legible, rather than every cycle under its relay marks
            sel = (t >= win[0]) & (t <= win[1])
            marks = [x for x in marks if win[0] <= x <= win[1]]
            return time_figure(t[sel], [series_from_run(run, c, sel) for c in names],
                               title=f"{title} (last {RECORDER_CYCLES} cycles)", marks=marks,
                               **size)
        return time_figure(t, [series_from_run(run, c) for c in names], title=title,
                           marks=marks, **size)
    if "-" not in name:
        raise KeyError(name)
    y, x = name.split("-", 1)
    if x not in chans or y not in chans:
        raise KeyError(name)
    sel = None
    free_piston = "free_piston" in m.patch.metrics
    if free_piston:
        win = last_cycles_window(run.chunk.events)
        if win is not None:
            sel = (run.times >= win[0]) & (run.times <= win[1])
    title = THESIS_FIGURES.get((x, y)) if free_piston else None
    if title is None:
        title = f"{m.patch.title}: {chans[y].label} against {chans[x].label}"
    if sel is not None:
        title += " (last 3 cycles)"
    return xy_figure(series_from_run(run, x, sel), series_from_run(run, y, sel), title=title,
                     **size)


def figure_has_data(fig: go.Figure) -> bool:
    return any(tr.x is not None and len(tr.x) > 1 for tr in fig.data)
