"""Free-piston metrics: stroke, clearances, frequency and the machine's state.

Both the analog run and the digital reference reduce to a list of velocity
reversals (outer and inner dead centres) with the exact displacement and
engine pressure there; the metrics of the last complete cycles follow from
that list alone, so the two are compared on equal terms.

States:

``steady``     the last cycles repeat: period and stroke within ``STEADY_TOL``
``runaway``    an amplifier overloaded during the cycles analysed, the run
               halted (a divider's divisor reached zero: a piston at a head),
               or a piston reached a head
``decaying``   the stroke shrinks cycle after cycle, or the piston stopped
``transient``  none of these yet: not settled by the end of the run

Overloads during the start-up transient (before the cycles analysed) are
reported but do not make the state ``runaway``: the first compression from
rest overshoots the steady clearance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

STEADY_TOL = 1e-4
"""Relative change of period and stroke over the last cycles for 'steady'."""
CYCLES = 3
"""How many complete cycles the metrics average over."""


@dataclass(frozen=True)
class Reversal:
    t_real: float        # s of the real machine
    odc: bool            # True: outer dead centre (x max); False: inner (x min)
    x_in: float
    p_engine_psia: float


def cycle_metrics(revs: list[Reversal], *, c_in: float, b_in: float, x_p_in: float,
                  overload_times_real: list[float] | None = None, halted: bool = False,
                  t_end_real: float | None = None) -> dict[str, Any]:
    odc = [r for r in revs if r.odc]
    idc = [r for r in revs if not r.odc]
    out: dict[str, Any] = {"cycles": max(len(odc) - 1, 0)}
    overloads = sorted(overload_times_real or [])
    if len(odc) < 2 or not idc:
        out.update({k: None for k in ("frequency_cpm", "stroke_in", "engine_clearance_in",
                                       "compressor_clearance_in", "bounce_clearance_in",
                                       "engine_effective_stroke_in", "peak_engine_pressure_psia")})
        out["steady"] = False
        out["state"] = "runaway" if halted else "decaying"
        return out
    # cycles ODC -> ODC, each with the IDC inside it
    cycles = []
    for a, b in zip(odc, odc[1:], strict=False):
        inner = [r for r in idc if a.t_real < r.t_real < b.t_real]
        if inner:
            cycles.append((a, inner[0], b))
    if not cycles:
        out["steady"] = False
        out["state"] = "runaway" if halted else "transient"
        return out
    last = cycles[-CYCLES:]
    periods = np.array([b.t_real - a.t_real for a, _, b in last])
    strokes = np.array([0.5 * (a.x_in + b.x_in) - i.x_in for a, i, b in last])
    x_max = last[-1][2].x_in
    x_min = last[-1][1].x_in
    period = float(np.mean(periods))
    out.update({
        "frequency_cpm": 60.0 / period,
        "stroke_in": float(x_max - x_min),
        "engine_clearance_in": float(x_min),
        "compressor_clearance_in": float(x_min + c_in),
        "bounce_clearance_in": float(b_in - x_max),
        "engine_effective_stroke_in": float(x_p_in - x_min),
        "peak_engine_pressure_psia": float(max(i.p_engine_psia for _, i, _ in last)),
        "cycles": len(cycles),
    })
    window_start = last[0][0].t_real
    overload_in_window = any(t >= window_start for t in overloads)
    steady = bool(len(last) >= 2 and np.ptp(periods) <= STEADY_TOL * period
                  and np.ptp(strokes) <= STEADY_TOL * np.mean(strokes))
    all_strokes = np.array([0.5 * (a.x_in + b.x_in) - i.x_in for a, i, b in cycles[-6:]])
    shrinking = bool(len(all_strokes) >= 4 and np.all(np.diff(all_strokes) < 0)
                     and all_strokes[-1] < all_strokes[0] * (1 - 10 * STEADY_TOL))
    stalled = t_end_real is not None and (t_end_real - revs[-1].t_real) > 3 * period
    if halted or overload_in_window or x_min <= 0.0:
        state = "runaway"
    elif steady:
        state = "steady"
    elif shrinking or stalled:
        state = "decaying"
    else:
        state = "transient"
    out["steady"] = steady and state == "steady"
    out["state"] = state
    out["steady_tolerance"] = STEADY_TOL
    out["overloads_real_s"] = overloads
    return out


def last_cycles_window(events: list[Any], cycles: int = 3, driver: str = "Av"
                       ) -> tuple[float, float] | None:
    """Computer times spanning the last ``cycles`` cycles (outer dead centre to outer dead
    centre, from the velocity relay driver's reversals); None before two of them."""
    odc = [e.t for e in events
           if e.element == driver and e.kind == "comparator" and e.value < 0]
    if len(odc) < 2:
        return None
    return odc[max(0, len(odc) - 1 - cycles)], odc[-1]


def from_run(machine: Any, chunk: Any, spec: dict[str, Any]) -> dict[str, Any]:
    """Free-piston metrics of an analog run (the velocity relay's reversals)."""
    ns = machine.net.namespace(machine.settings)
    alpha_t = ns.alpha_t
    driver = spec.get("velocity_driver", "Av")
    chans = machine.channels
    xi, pe = chans[spec.get("x", "x")], chans[spec.get("pressure", "P_E")]
    revs = []
    for e in chunk.events:
        if e.element == driver and e.kind == "comparator" and e.signals is not None:
            revs.append(Reversal(e.t / alpha_t, e.value < 0,
                                 float(e.signals[xi.signal] * xi.factor),
                                 float(e.signals[pe.signal] * pe.factor)))
    over = [e.t / alpha_t for e in chunk.events if e.kind == "overload"]

    def inch(name: str) -> float:
        return float(ns[name].to("inch").magnitude)

    return cycle_metrics(revs, c_in=inch("c"), b_in=inch("b"), x_p_in=inch("x_p"),
                         overload_times_real=over, halted=chunk.status != "ok",
                         t_end_real=chunk.t1 / alpha_t)
