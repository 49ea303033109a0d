"""Settings from results: least squares on a run's metrics (``beac fit``).

Section 16 prints what the thesis's machine did (600 cycles/min, a 17.5 in
stroke, 1.10 in engine clearance) but not every setting that made it do so
(the start-up, the bounce pressure's definition).  ``fit`` asks which settings
of this project's machine give those results: SciPy's bounded least squares
(``least_squares``, trust region reflective) on the relative differences of
the chosen metrics, each evaluation one point run exactly as a sweep runs it
(:func:`beac.jobs.points.run_point`), rescaled where it overloads, so that the
fit sees the machine, not the computer's clip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from ..engine.compile import parse_assignments
from ..engine.errors import BeacError, SettingError, shown

NUMERIC_METRICS = ("frequency_cpm", "stroke_in", "engine_clearance_in",
                   "compressor_clearance_in", "bounce_clearance_in",
                   "engine_effective_stroke_in", "peak_engine_pressure_psia")


@dataclass
class FitResult:
    patch: str
    settings: dict[str, float]           # the varied names at the optimum, patch units
    units: dict[str, str]
    targets: dict[str, float]
    achieved: dict[str, float | None]
    metrics: dict[str, Any]              # every metric at the optimum
    state: str
    scaling: str
    evaluations: int
    cost: float
    success: bool
    message: str
    history: list[dict[str, Any]] = field(default_factory=list)

    def residuals(self) -> dict[str, float | None]:
        return {k: (None if self.achieved[k] is None else self.achieved[k] - v)
                for k, v in self.targets.items()}

    def to_json(self) -> dict[str, Any]:
        return {"patch": self.patch, "settings": self.settings, "units": self.units,
                "targets": self.targets, "achieved": self.achieved,
                "residuals": self.residuals(), "state": self.state, "scaling": self.scaling,
                "evaluations": self.evaluations, "cost": self.cost, "success": self.success,
                "message": self.message,
                "metrics": {k: v for k, v in self.metrics.items()
                            if not isinstance(v, dict | list)}}


def parse_target(text: str) -> tuple[str, float]:
    """``frequency_cpm=600`` -> (name, value)."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise BeacError(f"--target takes NAME=VALUE, got {text!r}", field="--target")
    try:
        v = float(value)
    except ValueError:
        raise BeacError(f"--target {name}: {value.strip()!r} is not a number",
                        field=f"--target {name}") from None
    if not math.isfinite(v) or v == 0:
        raise BeacError(f"--target {name}: give a finite, non-zero value",
                        field=f"--target {name}")
    return name, v


def parse_vary(text: str) -> tuple[str, tuple[float, float]]:
    """``fuel_energy=40000:48000`` -> (name, (lo, hi)), in the patch's unit for the name."""
    name, sep, rng = text.partition("=")
    name = name.strip()
    parts = rng.split(":")
    if not sep or not name or len(parts) != 2:
        raise BeacError(f"--vary takes NAME=LO:HI, got {text!r}", field="--vary")
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise BeacError(f"--vary {name}: {rng!r} is not LO:HI of two numbers",
                        field=f"--vary {name}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
        raise BeacError(f"--vary {name}: the range {rng} is empty (LO must be below HI)",
                        field=f"--vary {name}")
    return name, (lo, hi)


def fit(patch_id: str, targets: dict[str, float], vary: dict[str, tuple[float, float]], *,
        settings: dict[str, Any] | None = None, until: float | None = None,
        until_real: float | None = None, start: dict[str, float] | None = None,
        autoscale: bool = True, max_evaluations: int = 80, rtol: float | None = None
        ) -> FitResult:
    """The values of ``vary`` (each within its range) whose run comes closest to ``targets``
    in relative least squares."""
    from ..jobs.points import compiled, run_point
    from .autoscale import rescale_point
    from .runs import duration_from
    if not targets:
        raise BeacError("give at least one --target NAME=VALUE", field="--target")
    if not vary:
        raise BeacError("give at least one --vary NAME=LO:HI", field="--vary")
    patch, net = compiled(patch_id, None)
    fixed = dict(settings or {})
    for name in targets:
        if name not in NUMERIC_METRICS:
            raise BeacError(f"target {shown(name)} is not a metric of the run (metrics: "
                            f"{', '.join(NUMERIC_METRICS)})", field=f"--target {name}")
    units: dict[str, str] = {}
    ns = net.namespace(parse_assignments(fixed, net))
    for name in vary:
        if name not in patch.parameters:
            raise SettingError(f"--vary {shown(name)} is not a parameter of '{patch.id}' "
                               f"(its parameters: {', '.join(sorted(patch.parameters))})",
                               field=f"--vary {name}")
        if name in fixed:
            raise SettingError(f"{shown(name)} is both varied and set", field=f"--vary {name}")
        q = ns[name]
        units[name] = f"{q.units:~}".replace(" ", "") if hasattr(q, "units") else ""
    until_c = duration_from(patch, until, until_real, ns.alpha_t)
    names = list(vary)
    lo = np.array([vary[n][0] for n in names])
    hi = np.array([vary[n][1] for n in names])
    x0 = []
    for i, n in enumerate(names):
        v = (start or {}).get(n)
        if v is None:
            q = ns[n]
            v = float(q.magnitude) if hasattr(q, "magnitude") else float(q)
        x0.append(min(max((v - lo[i]) / (hi[i] - lo[i]), 0.0), 1.0))
    tkeys = list(targets)
    tv = np.array([targets[k] for k in tkeys])
    history: list[dict[str, Any]] = []
    cache: dict[tuple[float, ...], dict[str, Any]] = {}

    def point(u: np.ndarray) -> dict[str, Any]:
        key = tuple(float(x) for x in u)
        if key in cache:
            return cache[key]
        vals = lo + np.clip(u, 0.0, 1.0) * (hi - lo)
        a = {**fixed, **{n: f"{float(v)!r} {units[n]}".strip() for n, v in zip(names, vals,
                                                                         strict=True)}}
        res = run_point(patch, net, a, until_c, rtol=rtol)
        if autoscale:
            res = rescale_point(patch, net, a, until_c, res,
                                lambda b: run_point(patch, net, b, until_c, rtol=rtol),
                                rtol=rtol)
        res["_values"] = dict(zip(names, map(float, vals), strict=True))
        cache[key] = res
        history.append({"values": res["_values"], "state": res.get("state"),
                        **{k: res["metrics"].get(k) for k in tkeys}})
        return res

    def residual(u: np.ndarray) -> np.ndarray:
        res = point(u)
        m = res["metrics"]
        got = np.array([np.nan if m.get(k) is None else float(m[k]) for k in tkeys])
        r = (got - tv) / np.abs(tv)
        if res.get("state") != "steady" or not np.all(np.isfinite(r)):
            # no steady cycle here: a large, smooth-enough penalty that points back inside
            return np.full(len(tkeys), 1.0) + np.nan_to_num(np.abs(r), nan=1.0)
        return r

    sol = least_squares(residual, np.array(x0), bounds=(0.0, 1.0), x_scale=1.0,
                        diff_step=1e-3, max_nfev=max_evaluations, xtol=1e-10, ftol=1e-12,
                        gtol=1e-12)
    best = point(sol.x)
    m = best["metrics"]
    return FitResult(patch.id, dict(best["_values"]), units, dict(targets),
                     {k: m.get(k) for k in tkeys}, m, str(best.get("state")),
                     str(best.get("scaling", "as patched")), len(history), float(sol.cost),
                     bool(sol.success), str(sol.message), history)


def summary(r: FitResult) -> str:
    """What ``beac fit`` prints."""
    lines = [f"fit of {r.patch}: {r.evaluations} runs, {r.message}", "", "settings found:"]
    for k, v in r.settings.items():
        lines.append(f"  {k} = {v:.6g} {r.units.get(k, '')}".rstrip())
    lines += ["", f"{'metric':<28} {'target':>10} {'achieved':>10} {'difference':>11}"]
    for k, t in r.targets.items():
        a = r.achieved[k]
        lines.append(f"{k:<28} {t:>10.4g} " + ("—" if a is None else
                                                f"{a:>10.4f} {100 * (a - t) / t:>+10.3f}%"))
    others = [k for k in NUMERIC_METRICS if k not in r.targets and r.metrics.get(k) is not None]
    if others:
        lines += ["", "not fitted:"] + [f"  {k} = {r.metrics[k]:.4f}" for k in others]
    lines += ["", f"state {r.state}; scaling {r.scaling}"]
    return "\n".join(lines)
