"""A sweep's results as a table (JSON, CSV) and as a map (heat map of the state)."""

from __future__ import annotations

import csv
import io
import re
from typing import Any

import numpy as np
import plotly.graph_objects as go

FREE_PISTON = ["frequency_cpm", "stroke_in", "engine_clearance_in", "compressor_clearance_in",
               "bounce_clearance_in", "engine_effective_stroke_in", "peak_engine_pressure_psia",
               "cycles", "steady", "overloaded_amplifiers"]
STATES = ["steady", "transient", "decaying", "overloaded", "runaway", "error"]
STATE_COLOURS = {"steady": "#2e8b57", "transient": "#e0b040", "decaying": "#4a78c0",
                 "overloaded": "#8e44ad", "runaway": "#c0392b", "error": "#555555"}

_NUM = re.compile(r"^\s*([-+0-9.eEinfa]+)\s*(.*)$")


def split_value(v: Any) -> tuple[float | None, str]:
    """``"30000.0 foot * force_pound"`` → (30000.0, unit); a number → (v, "")."""
    if isinstance(v, bool):
        return float(v), ""
    if isinstance(v, int | float):
        return float(v), ""
    m = _NUM.match(str(v))
    if not m:
        return None, ""
    try:
        return float(m.group(1)), m.group(2).strip()
    except ValueError:
        return None, ""


def swept_names(job: dict[str, Any], points: list[dict[str, Any]]) -> list[str]:
    grid = job["request"].get("grid")
    if grid:
        return list(grid)
    names: dict[str, None] = {}
    for p in points:
        names.update(dict.fromkeys(p["params"]))
    return list(names)


def rows(job: dict[str, Any], points: list[dict[str, Any]]) -> tuple[list[str], list[dict]]:
    names = swept_names(job, points)
    metric_cols: list[str] = []
    for p in points:
        res = p["result"] or {}
        for k, v in (res.get("metrics") or {}).items():
            if k not in metric_cols and not isinstance(v, list | dict) and (
                    k in FREE_PISTON or "frequency_cpm" not in (res.get("metrics") or {})):
                metric_cols.append(k)
    order = [c for c in FREE_PISTON if c in metric_cols] + \
            [c for c in metric_cols if c not in FREE_PISTON]
    scaled = any("scaling" in (p["result"] or {}) for p in points)
    cols = ["idx", *names, "state", *(["scaling"] if scaled else []), *order, "status",
            "error"]
    out = []
    for p in points:
        res = p["result"] or {}
        row: dict[str, Any] = {"idx": p["idx"]}
        for n in names:
            row[n] = split_value(p["params"].get(n))[0]
        row["state"] = res.get("state") if p["status"] != "pending" else "pending"
        if scaled:
            row["scaling"] = res.get("scaling", "")
        met = res.get("metrics") or {}
        for c in order:
            row[c] = met.get(c)
        row["status"] = res.get("status", p["status"])
        row["error"] = res.get("error", "")
        out.append(row)
    return cols, out


def units(job: dict[str, Any], points: list[dict[str, Any]]) -> dict[str, str]:
    out = {}
    for n in swept_names(job, points):
        for p in points:
            if n in p["params"]:
                out[n] = split_value(p["params"][n])[1]
                break
    return out


def to_csv(cols: list[str], table: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in table:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})
    return buf.getvalue()


def steady_ranges(job: dict[str, Any], points: list[dict[str, Any]], along: str
                  ) -> list[dict[str, Any]]:
    """For each value of the other axes: the range of ``along`` where the state is steady."""
    cols, table = rows(job, points)
    others = [n for n in swept_names(job, points) if n != along]
    groups: dict[tuple, list[dict]] = {}
    for r in table:
        groups.setdefault(tuple(r[o] for o in others), []).append(r)
    out = []
    for key, rs in sorted(groups.items(), key=lambda kv: tuple(x or 0 for x in kv[0])):
        steady = sorted(r[along] for r in rs if r["state"] == "steady")
        out.append({**dict(zip(others, key, strict=True)),
                    f"{along}_steady_min": steady[0] if steady else None,
                    f"{along}_steady_max": steady[-1] if steady else None,
                    "steady_points": len(steady), "points": len(rs)})
    return out


def map_figure(job: dict[str, Any], points: list[dict[str, Any]], metric: str = "state",
               *, width: int = 1000, height: int = 700) -> go.Figure:
    """Heat map over the first two swept names (a line plot for one)."""
    cols, table = rows(job, points)
    names = swept_names(job, points)
    u = units(job, points)
    label = {n: f"{n} [{u[n]}]" if u.get(n) else n for n in names}
    title = job["request"].get("patch") or "inline patch"
    fig = go.Figure()
    layout = dict(width=width, height=height, paper_bgcolor="white", plot_bgcolor="#fbfaf5",
                  font=dict(family="DejaVu Sans, Arial, sans-serif", size=14),
                  margin=dict(l=90, r=40, t=80, b=70))
    if metric != "state" and metric not in cols:
        raise KeyError(metric)
    if len(names) >= 2:
        xs = sorted({r[names[0]] for r in table})
        ys = sorted({r[names[1]] for r in table})
        z = np.full((len(ys), len(xs)), np.nan)
        text = [["" for _ in xs] for _ in ys]
        for r in table:
            i, j = ys.index(r[names[1]]), xs.index(r[names[0]])
            st = r["state"]
            z[i, j] = (STATES.index(st) if st in STATES else np.nan) if metric == "state" \
                else (np.nan if r.get(metric) is None else float(r[metric]))
            text[i][j] = f"{st}" + (f", {r['frequency_cpm']:.1f} cpm"
                                    if r.get("frequency_cpm") else "")
        if metric == "state":
            n = len(STATES)
            scale = []
            for k, s in enumerate(STATES):
                scale += [[k / n, STATE_COLOURS[s]], [(k + 1) / n, STATE_COLOURS[s]]]
            fig.add_trace(go.Heatmap(x=xs, y=ys, z=z, zmin=-0.5, zmax=n - 0.5, colorscale=scale,
                                     text=text, hoverinfo="x+y+text",
                                     colorbar=dict(tickvals=list(range(n)), ticktext=STATES,
                                                   title=dict(text="state"))))
        else:
            fig.add_trace(go.Heatmap(x=xs, y=ys, z=z, text=text, colorscale="Viridis",
                                     colorbar=dict(title=dict(text=metric))))
        layout.update(xaxis=dict(title=dict(text=label[names[0]])),
                      yaxis=dict(title=dict(text=label[names[1]])))
    else:
        x = [r[names[0]] for r in table]
        y = [r.get("frequency_cpm") if metric == "state" else r.get(metric) for r in table]
        colours = [STATE_COLOURS.get(r["state"], "#999") for r in table]
        fig.add_trace(go.Scatter(x=x, y=y, mode="markers+lines", marker=dict(color=colours,
                                                                             size=10),
                                 line=dict(color="#bbb"), text=[r["state"] for r in table]))
        layout.update(xaxis=dict(title=dict(text=label[names[0]])),
                      yaxis=dict(title=dict(text="frequency_cpm" if metric == "state"
                                            else metric)))
    layout["title"] = dict(text=f"{title}: {metric} over the sweep", x=0.5)
    fig.update_layout(**layout)
    return fig
