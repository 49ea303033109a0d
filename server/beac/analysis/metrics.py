"""Metrics a patch declares in its ``[metrics]`` table, worked out from a run.

Kinds:

``frequency``
    Cycles per second of the machine, from the upward crossings of a channel
    through its mean over the run's second half (or, with ``watch``, from the
    exactly located crossings of a declared watch).  Reported in computer
    time (``frequency_computer_hz``) and in the real machine's time.
``final`` / ``max`` / ``min`` / ``mean``
    Of a channel, in its physical unit; ``over = "last_cycle"`` restricts
    max/min/mean to the last complete cycle of the ``frequency`` metric.
``events``
    How many events an element had (relay switchings, limiter hits …).
``free_piston``
    The free-piston metrics of :mod:`beac.analysis.freepiston`, merged into
    the top level (frequency_cpm, stroke_in, clearances, state …).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..engine.errors import PatchError, shown
from ..engine.integrate import Event

KINDS = ("frequency", "final", "max", "min", "mean", "events", "free_piston")


def upward_crossings(t: np.ndarray, x: np.ndarray, level: float) -> np.ndarray:
    """Times where ``x`` crosses ``level`` upwards (linear between samples)."""
    d = x - level
    idx = np.nonzero((d[:-1] < 0) & (d[1:] >= 0))[0]
    if idx.size == 0:
        return np.empty(0)
    frac = -d[idx] / (d[idx + 1] - d[idx])
    return t[idx] + frac * (t[idx + 1] - t[idx])


def compute(declared: Mapping[str, Mapping[str, Any]], times: np.ndarray,
            channels: Mapping[str, np.ndarray], units: Mapping[str, str],
            events: list[Event], alpha_t: float, source: str = "",
            run: Any = None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    cycle: tuple[float, float] | None = None
    for name, spec in declared.items():
        kind = spec.get("kind")
        if kind not in KINDS:
            raise PatchError(f"unknown metric kind {shown(kind)} (known: {', '.join(KINDS)})",
                             source=source, field=f"metrics.{name}.kind")
        if kind == "free_piston":
            from .freepiston import from_run
            out.update(from_run(run.machine, run.chunk, dict(spec)))
            continue
        if kind == "events":
            el = spec.get("element")
            out[name] = sum(1 for e in events if e.element == el)
            continue
        ch = spec.get("channel")
        if ch not in channels:
            raise PatchError(f"metric reads unknown channel {shown(ch)}", source=source,
                             field=f"metrics.{name}.channel")
        x = channels[ch]
        if x.size == 0:
            out[name] = None
            continue
        if kind == "frequency":
            if "watch" in spec:
                up = np.array([e.t for e in events if e.kind == "watch"
                               and e.element == spec["watch"] and e.value > 0])
            else:
                half = times >= times[0] + 0.5 * (times[-1] - times[0])
                level = float(np.mean(x[half])) if half.any() else float(np.mean(x))
                up = upward_crossings(times, x, level)
            if up.size >= 2:
                periods = np.diff(up)
                cycles = spec.get("cycles", 5)
                if isinstance(cycles, bool) or not isinstance(cycles, int) or cycles < 1:
                    raise PatchError("cycles must be a whole number of at least 1",
                                     source=source, field=f"metrics.{name}.cycles")
                n = min(len(periods), cycles)
                period = float(np.mean(periods[-n:]))
                out[name] = {"computer_hz": 1.0 / period, "real_hz": alpha_t / period,
                             "real_cpm": 60.0 * alpha_t / period, "period_computer_s": period,
                             "cycles": int(up.size - 1)}
                cycle = (float(up[-2]), float(up[-1]))
            else:
                out[name] = None
            continue
        sel = np.ones_like(x, dtype=bool)
        if spec.get("over") == "last_cycle" and cycle is not None:
            sel = (times >= cycle[0]) & (times <= cycle[1])
        xs = x[sel]
        val = {"final": x[-1], "max": np.max(xs), "min": np.min(xs), "mean": np.mean(xs)}[kind]
        out[name] = {"value": float(val), "unit": units.get(ch, "V")}
    return out
