"""Job requests: validated completely before anything is queued.

A request names a patch (an id, or an inline patch validated as a file would
be), fixed settings, a duration, and for a sweep the points: a grid (name →
start, stop, count, linear or log) or an explicit list.  Every check that can
fail fails here, with the field named: unknown names, units that do not
convert, pots outside 0–1, empty or absurd grids (the point count is
multiplied out before a single point is made), durations over the cap.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..analysis.runs import duration_from
from ..engine.compile import parse_assignments
from ..engine.errors import BeacError, SettingError
from ..engine.machine import options_for
from ..engine.units import parse_unit
from .points import DEFAULT_POINT_WALL_S, compiled

Scalar = float | int | str | bool


class GridAxis(BaseModel):
    model_config = ConfigDict(extra="forbid")

    start: float
    stop: float
    count: int = Field(..., description="points on this axis, ends included")
    scale: Literal["linear", "log"] = "linear"
    unit: str | None = Field(None, max_length=50,
                             description="unit of start/stop (default: the patch's)")


class JobBase(BaseModel):
    model_config = ConfigDict(extra="forbid")

    patch: str | None = Field(None, max_length=200, description="a patch id (/api/patches)")
    patch_text: str | None = Field(None, max_length=400_000,
                                   description="an inline patch (TOML), instead of an id")
    settings: dict[str, Scalar] = Field(default_factory=dict, max_length=200,
                                        description="NAME: VALUE for every point, as --set")
    until: float | None = Field(None, description="computer seconds per point")
    until_real: float | None = Field(None, description="seconds of the real machine per point")
    rtol: float | None = Field(None, ge=1e-14, le=1e-3, description="solver tolerance "
                               "(also atol); default: the patch's")


class RunJobRequest(JobBase):
    sample_dt: float | None = Field(None, description="sample interval, computer seconds")
    outputs: list[str] | None = Field(None, max_length=100,
                                      description="channels to keep (default: all)")


class SweepRequest(JobBase):
    grid: dict[str, GridAxis] | None = Field(None, max_length=8)
    points: list[dict[str, Scalar]] | None = Field(None, description="explicit points")
    autoscale: bool | None = Field(None, description="rescale each point that overloads "
                                   "(as beac scale does) and run it again; the table says "
                                   "which scaling each point used")


@dataclass
class Limits:
    max_points: int
    max_computer_s: float
    max_samples: int
    max_point_wall_s: float | None = DEFAULT_POINT_WALL_S
    """Wall-clock seconds a point may run before it is stopped and stored as failed."""


@dataclass
class Validated:
    kind: str
    request: dict[str, Any]
    points: list[dict[str, Any]]
    until: float
    hash: str


def _fail(msg: str, field: str) -> BeacError:
    return SettingError(msg, field=field)




def _patch(req: JobBase) -> tuple[Any, Any]:
    if (req.patch is None) == (req.patch_text is None):
        raise _fail("give either 'patch' (an id) or 'patch_text' (an inline patch)", "patch")
    if req.patch is not None:
        # an id names a runnable patch of the library, never a path (load_runnable)
        try:
            patch, net = compiled(req.patch, None)
        except BeacError as exc:
            if exc.field == "patch":
                raise _fail(exc.message, "patch") from None
            raise
    else:
        patch, net = compiled(None, req.patch_text)
    if patch.kind != "patch":
        raise _fail(f"'{req.patch or 'inline'}' is a sub-circuit, not a runnable patch", "patch")
    return patch, net


def _axis_values(name: str, ax: GridAxis) -> np.ndarray:
    f = f"grid.{name}"
    if not (math.isfinite(ax.start) and math.isfinite(ax.stop)):
        raise _fail("start and stop must be finite numbers", f)
    if ax.count > 1 and ax.start == ax.stop:
        raise _fail("start equals stop: use count 1 for a single value", f)
    if ax.count == 1 and ax.start != ax.stop:
        raise _fail("count 1 needs start == stop (or give count >= 2)", f"{f}.count")
    if ax.scale == "log":
        if ax.start <= 0 or ax.stop <= 0:
            raise _fail("a log axis needs positive start and stop", f)
        vals = np.geomspace(ax.start, ax.stop, ax.count)
    else:
        with np.errstate(over="ignore", invalid="ignore"):
            vals = np.linspace(ax.start, ax.stop, ax.count)
    if not np.all(np.isfinite(vals)):
        raise _fail("the values from start to stop overflow double precision: keep them "
                    "within ±1e307", f)
    return vals


def _unit_of(net: Any, name: str, given: str | None) -> str:
    if given:
        parse_unit(given, field=f"grid.{name}.unit")      # a unit, and nothing else
        return given
    if name in net.patch.pots:
        return ""
    q = net.namespace()[name] if name in net.namespace().values else None
    if q is None or not hasattr(q, "units") or q.dimensionless:
        return ""
    return f"{q.units:~}"


def _value(v: float, unit: str) -> Any:
    return float(v) if not unit else f"{float(v)!r} {unit}"


def request_hash(kind: str, body: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps([kind, body], sort_keys=True).encode()).hexdigest()


def _patch_settings_duration(req: JobBase, lim: Limits, who: str
                              ) -> tuple[Any, Any, Any, float]:
    """The patch, its compiled network, the request's settings (checked: values, ranges,
    units) and the duration in computer seconds (checked against the cap of ``who``: a run
    or a point)."""
    patch, net = _patch(req)
    settings = parse_assignments(dict(req.settings), net)
    net.build_params(settings)
    # the solver options a point will run with: the request's rtol or the patch's [run]
    options_for(patch, rtol=req.rtol, atol=req.rtol)
    alpha_t = net.namespace(settings).alpha_t
    until = duration_from(patch, req.until, req.until_real, alpha_t,
                          cap=(lim.max_computer_s, f" a {who} may take"))
    return patch, net, settings, until


def validate_run(req: RunJobRequest, lim: Limits) -> Validated:
    patch, net, settings, until = _patch_settings_duration(req, lim, "run")
    dt = req.sample_dt if req.sample_dt is not None else float(patch.run.get("sample_dt", 0.01))
    if not (math.isfinite(dt) and dt > 0):
        raise _fail("sample_dt must be a positive number", "sample_dt")
    if until / dt > lim.max_samples:
        raise _fail(f"{until / dt:.4g} samples is more than the {lim.max_samples} a run may "
                    "compute: raise sample_dt", "sample_dt")
    chans = net.channels(settings)
    for name in req.outputs or []:
        if name not in chans:
            raise _fail(f"no channel '{name}' (channels: {', '.join(chans)})", "outputs")
    body = req.model_dump(exclude_none=True)
    body["sample_dt"] = dt
    return Validated("run", body, [{}], until, request_hash("run", body))


MAX_FULL_CHECKS = 64
"""Explicit points checked in full (values, units, ranges) before a sweep is queued.

A full check builds the point's parameters (about 1 ms each: 20,000 points would take
20 s of the server); the points chosen cover every name's extremes and every spelling
of its unit, and any other point that is bad fails on its own, as a failed point with
the message, when it runs.
"""

_NUMBER = re.compile(r"^\s*([-+]?(?:\d[\d_]*\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*)$", re.S)


def points_to_check(points: list[dict[str, Any]], cap: int = MAX_FULL_CHECKS) -> list[int]:
    """The indices of the points a sweep checks in full: the first and the last, and for
    each name and each way its value is written (a number, a unit, an expression) the
    points with the smallest and the largest magnitude, at most ``cap`` in all."""
    lo: dict[tuple[str, str], tuple[float, int]] = {}
    hi: dict[tuple[str, str], tuple[float, int]] = {}
    for i, pt in enumerate(points):
        for name, v in pt.items():
            if isinstance(v, bool):
                key, mag = (name, "bool"), 0.0
            elif isinstance(v, int | float):
                key, mag = (name, ""), float(v)
            else:
                m = _NUMBER.match(str(v))
                try:
                    key, mag = ((name, m.group(2).strip()), float(m.group(1).replace("_", ""))) \
                        if m else ((name, str(v)), 0.0)
                except (ValueError, OverflowError):
                    key, mag = (name, str(v)), 0.0
            if not math.isfinite(mag):
                mag = math.copysign(math.inf, mag) if not math.isnan(mag) else 0.0
            if key not in lo or mag < lo[key][0]:
                lo[key] = (mag, i)
            if key not in hi or mag > hi[key][0]:
                hi[key] = (mag, i)
    chosen = dict.fromkeys([0, len(points) - 1])
    for key in lo:
        chosen.update(dict.fromkeys([lo[key][1], hi[key][1]]))
        if len(chosen) >= cap:
            break
    return list(chosen)[:cap]


def validate_sweep(req: SweepRequest, lim: Limits) -> Validated:
    _, net, _, until = _patch_settings_duration(req, lim, "point")
    fixed = dict(req.settings)
    if (req.grid is None) == (req.points is None):
        raise _fail("give either 'grid' or 'points'", "grid")
    points: list[dict[str, Any]]
    if req.grid is not None:
        if not req.grid:
            raise _fail("the grid is empty: give at least one axis", "grid")
        n = 1
        for name, ax in req.grid.items():
            if ax.count < 1:
                raise _fail(f"count must be at least 1, got {ax.count}", f"grid.{name}.count")
            n *= ax.count
            if n > lim.max_points:
                raise _fail(f"the grid has more than {lim.max_points} points (the cap per "
                            "sweep): coarsen it or split the sweep", "grid")
        axes = []
        for name, ax in req.grid.items():
            if name in fixed:
                raise _fail(f"'{name}' is both swept and fixed in settings", f"grid.{name}")
            unit = _unit_of(net, name, ax.unit)
            vals = _axis_values(name, ax)
            axes.append([(name, _value(v, unit)) for v in vals])
            # both ends: names, units and ranges (a pot's 0–1) checked now
            for v in (vals[0], vals[-1]):
                try:
                    net.build_params(parse_assignments({**fixed, name: _value(v, unit)}, net))
                except BeacError as exc:
                    raise _fail(exc.message, f"grid.{name}") from None
        points = [dict(combo) for combo in itertools.product(*axes)]
    else:
        assert req.points is not None
        if not req.points:
            raise _fail("the list of points is empty", "points")
        if len(req.points) > lim.max_points:
            raise _fail(f"{len(req.points)} points is more than the {lim.max_points} allowed "
                        "per sweep", "points")
        points = []
        for i, pt in enumerate(req.points):
            if not pt:
                raise _fail("a point must set at least one name", f"points[{i}]")
            try:
                parse_assignments({**fixed, **pt}, net)      # names: cheap, every point
            except BeacError as exc:
                raise _fail(exc.message, f"points[{i}].{exc.field or ''}".rstrip(".")) from None
            points.append(dict(pt))
        for i in points_to_check(points):
            try:
                net.build_params(parse_assignments({**fixed, **points[i]}, net))
            except BeacError as exc:
                raise _fail(exc.message, f"points[{i}].{exc.field or ''}".rstrip(".")) from None
    body = req.model_dump(exclude_none=True)
    return Validated("sweep", body, points, until, request_hash("sweep", body))


def parse_grid_option(text: str) -> tuple[str, GridAxis]:
    """``NAME=START:STOP:COUNT[:log]`` (the CLI's ``--grid``)."""
    if "=" not in text:
        raise _fail(f"--grid takes NAME=START:STOP:COUNT[:log], got {text!r}", "--grid")
    name, spec = (s.strip() for s in text.split("=", 1))
    parts = spec.split(":")
    if len(parts) not in (3, 4) or not name:
        raise _fail(f"--grid takes NAME=START:STOP:COUNT[:log], got {text!r}", "--grid")
    try:
        start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise _fail(f"--grid {name}: START and STOP must be numbers and COUNT an integer, "
                    f"got {spec!r}", "--grid") from None
    scale = parts[3].strip() if len(parts) == 4 else "linear"
    if scale not in ("linear", "log"):
        raise _fail(f"--grid {name}: the scale must be 'log' or 'linear', got {scale!r}",
                    "--grid")
    return name, GridAxis(start=start, stop=stop, count=count, scale=scale)  # type: ignore[arg-type]
