"""Free-piston metrics: stroke, clearances, frequency and the machine's state.

Both the analog run and the digital reference reduce to a list of velocity
reversals (outer and inner dead centres) with the exact displacement and
engine pressure there; the metrics of the last complete cycles follow from
that list alone, so the two are compared on equal terms.

States:

``steady``     the last cycles repeat: period and stroke within ``STEADY_TOL``
``overloaded`` an amplifier reached ±50 V (or clipped at 51 V) during the cycles
               analysed: the figures are the clipped computer's, not the machine's
               (rescale, ``beac scale``, or sweep with ``--autoscale``)
``runaway``    the run halted (a divider's divisor reached zero: a piston at a
               head) or a piston reached a head.  In the ideal equations the gas
               pressures stop the piston short of its heads; on the computer a head
               strike follows a clipped pressure, so a runaway point that lists
               overloads is one to rerun unclipped (``--autoscale`` does)
``decaying``   the stroke shrinks cycle after cycle, or the piston stopped
``transient``  none of these yet: not settled by the end of the run

An amplifier is overloaded in a cycle when its output leaves ±50 V during it,
whatever its latched lamp says (the lamp lights once, at the first excursion;
the engine reports every excursion).  Overloads during the start-up transient,
before the cycles analysed, are reported but do not make the state
``overloaded``: the first compression from rest overshoots the steady clearance,
and the cycle the machine then settles into is the machine's.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable
from functools import lru_cache
from itertools import repeat
from typing import Any, NamedTuple

import numpy as np

from ..engine.elements import LINEAR_RANGE_V
from ..engine.units import Q_

STEADY_TOL = 1e-4
"""Relative change of period and stroke over the last cycles for 'steady'."""
CYCLES = 3
"""How many complete cycles the metrics average over."""


class Reversal(NamedTuple):
    t_real: float        # s of the real machine
    odc: bool            # True: outer dead centre (x max); False: inner (x min)
    x_in: float
    p_engine_psia: float


@lru_cache(maxsize=64)
def _inches_per(units: Any) -> float:
    """Inches in one of ``units`` (a length; pint's conversion, kept per unit)."""
    return float(Q_(1.0, units).to("inch").magnitude)


OverloadsSince = Callable[[float], dict[str, dict[str, Any]]]
"""Real time -> the amplifiers overloaded from then to the end of the run, each with
``peak_v`` (the largest |output| seen, volts), ``clipped`` (the glow tube engaged),
``clips`` (how often) and ``first_real_s``."""


def cycle_metrics(revs: list[Reversal], *, c_in: float, b_in: float, x_p_in: float,
                  overload_times_real: list[float] | None = None, halted: bool = False,
                  t_end_real: float | None = None,
                  overloads_since: OverloadsSince | None = None,
                  unclipped: bool = False) -> dict[str, Any]:
    """The metrics of the last ``CYCLES`` cycles of ``revs`` and the machine's state.

    ``overloads_since`` tells which amplifiers overloaded in the cycles analysed
    (None: a digital solution, which has no amplifiers).  With ``unclipped`` (ideal
    amplifiers, no glow tube) they are listed, as the volts a real BEAC would have
    needed, but the computation was not clipped and the state is the machine's."""
    odc = [r for r in revs if r.odc]
    idc = [r for r in revs if not r.odc]
    out: dict[str, Any] = {"cycles": max(len(odc) - 1, 0)}
    overloads = sorted(overload_times_real or [])
    out["overloads_real_s"] = overloads
    out["overloaded_amplifiers"] = ""
    out["overloads_in_cycles"] = {}
    if len(odc) < 2 or not idc:
        out.update({k: None for k in ("frequency_cpm", "stroke_in", "engine_clearance_in",
                                       "compressor_clearance_in", "bounce_clearance_in",
                                       "engine_effective_stroke_in", "peak_engine_pressure_psia")})
        out["steady"] = False
        out["state"] = "runaway" if halted else "decaying"
        _whole_run(out, overloads_since)
        return out
    # cycles ODC -> ODC, each with the IDC inside it
    cycles = []
    idc_t = [r.t_real for r in idc]     # in time order, as the reversals are
    for a, b in zip(odc, odc[1:], strict=False):
        k = bisect.bisect_right(idc_t, a.t_real)
        if k < len(idc) and idc_t[k] < b.t_real:
            cycles.append((a, idc[k], b))
    if not cycles:
        out["steady"] = False
        out["state"] = "runaway" if halted else "transient"
        _whole_run(out, overloads_since)
        if not halted and not unclipped and out["overloads_in_cycles"]:
            out["state"] = "overloaded"
        return out
    # a handful of numbers each: plain floats (numpy's call costs more than the sums)
    last = cycles[-CYCLES:]
    periods = [b.t_real - a.t_real for a, _, b in last]
    strokes = [0.5 * (a.x_in + b.x_in) - i.x_in for a, i, b in last]
    x_max = last[-1][2].x_in
    x_min = last[-1][1].x_in
    period = sum(periods) / len(periods)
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
    in_window = overloads_since(window_start) if overloads_since is not None else {}
    out["analysed_from_real_s"] = float(window_start)
    out["overloads_in_cycles"] = in_window
    out["overloaded_amplifiers"] = ", ".join(in_window)
    steady = bool(len(last) >= 2 and max(periods) - min(periods) <= STEADY_TOL * period
                  and max(strokes) - min(strokes) <= STEADY_TOL * sum(strokes) / len(strokes))
    all_strokes = [0.5 * (a.x_in + b.x_in) - i.x_in for a, i, b in cycles[-6:]]
    shrinking = bool(len(all_strokes) >= 4
                     and all(b < a for a, b in zip(all_strokes, all_strokes[1:], strict=False))
                     and all_strokes[-1] < all_strokes[0] * (1 - 10 * STEADY_TOL))
    stalled = t_end_real is not None and (t_end_real - revs[-1].t_real) > 3 * period
    if halted or x_min <= 0.0:
        state = "runaway"
    elif in_window and not unclipped:
        state = "overloaded"
    elif steady:
        state = "steady"
    elif shrinking or stalled:
        state = "decaying"
    else:
        state = "transient"
    out["steady"] = steady and state == "steady"
    out["state"] = state
    out["steady_tolerance"] = STEADY_TOL
    return out


def _whole_run(out: dict[str, Any], overloads_since: OverloadsSince | None) -> None:
    """No complete cycle to analyse: the overloads of the whole run are the ones that count."""
    if overloads_since is not None:
        out["overloads_in_cycles"] = overloads_since(0.0)
        out["overloaded_amplifiers"] = ", ".join(out["overloads_in_cycles"])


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
    log = chunk.events
    k = np.flatnonzero(log.mask(kind="comparator", element=driver))
    # (numpy's arithmetic rounds as Python's does; the tuples are made without calling
    # the named tuple's constructor once per reversal)
    revs = list(map(tuple.__new__, repeat(Reversal), zip(
        (log.times[k] / alpha_t).tolist(), (log.values[k] < 0).tolist(),
        (log.signals[k, xi.signal] * xi.factor).tolist(),
        (log.signals[k, pe.signal] * pe.factor).tolist(), strict=True)))
    lamps = machine.sim.lamps
    first = sorted(t / alpha_t for t in lamps.values() if t is not None)

    def inch(name: str) -> float:
        q = ns[name]
        return float(q.magnitude) * _inches_per(q.units)

    return cycle_metrics(revs, c_in=inch("c"), b_in=inch("b"), x_p_in=inch("x_p"),
                         overload_times_real=first, halted=chunk.status != "ok",
                         t_end_real=chunk.t1 / alpha_t,
                         overloads_since=lambda t: overloads_since(machine, chunk, t * alpha_t),
                         unclipped=bool(machine.settings.unclipped))


def overloads_since(machine: Any, chunk: Any, t0: float) -> dict[str, dict[str, Any]]:
    """The amplifiers whose output was outside ±50 V at some time from ``t0`` (computer
    seconds) to the end of ``chunk``: from the engine's overload events (one per
    excursion past 50 V, and its return), the glow-tube clips, and the samples."""
    net = machine.net
    alpha_t = machine.alpha_t
    amps = net.lamp_index
    log = chunk.events
    out: dict[str, dict[str, Any]] = {}
    outside: dict[str, float] = {}          # amplifier -> start of its excursion
    # read from the log's arrays: an overloaded point logs an excursion or two a cycle, a
    # point inside the range none (its log holds the metrics' own elements' events)
    on_amp = log.mask(element=amps)
    if on_amp.any():
        ov = np.flatnonzero(on_amp & log.mask(kind=("overload", "overload_end")))
        ends = log.mask(kind="overload_end")[ov].tolist()
        for t, end, el in zip(log.times[ov].tolist(), ends, log.elements_at(ov), strict=True):
            if not end:
                outside.setdefault(el, t)
            else:
                start = outside.pop(el, chunk.t0)   # outside since the chunk began
                if t >= t0:
                    _note(out, el, max(start, t0) / alpha_t)
        # a limiter that engaged with its output past 50 V: the glow tubes clipped it (a
        # limiter engages twice a cycle, a clip is rare)
        lim = np.flatnonzero(on_amp & log.mask(kind=("limit_hi", "limit_lo"))
                             & (log.times >= t0) & (log.values != 0))
        names = log.elements_at(lim)
        at = log.signals[lim, [net.signal_index[e] for e in names]]
        for k in np.flatnonzero(np.abs(at) >= LINEAR_RANGE_V).tolist():
            rec = _note(out, names[k], float(log.times[lim[k]]) / alpha_t)
            rec["clipped"] = True
            rec["clips"] += 1
    for el, start in outside.items():        # still outside at the end of the run
        _note(out, el, max(start, t0) / alpha_t)
    # a lamp lit before the run's first event and never back inside the range
    for el, t_lit in (machine.sim.lamps.items() if machine.sim.b.lamp_on.any() else ()):
        if t_lit is not None and el not in out and _still_outside(machine, el):
            _note(out, el, max(t_lit, t0) / alpha_t)
    if not out:
        return out
    times, values = chunk.times, chunk.values
    sel = times >= t0 if times.size else np.zeros(0, bool)
    late = log.times >= t0
    for el, rec in out.items():
        sig = net.signal_index[el]
        peak = LINEAR_RANGE_V
        if sel.any():
            peak = max(peak, float(np.max(np.abs(values[sel, sig]))))
        at = log.signals[late & log.mask(element=el), sig]
        if at.size:
            peak = max(peak, float(np.max(np.abs(at))))
        rec["peak_v"] = round(peak, 3)
    return {k: out[k] for k in sorted(out, key=lambda k: (len(k), k))}


def _note(out: dict[str, dict[str, Any]], el: str, t_real: float) -> dict[str, Any]:
    rec = out.get(el)
    if rec is None:
        rec = out[el] = {"peak_v": LINEAR_RANGE_V, "clipped": False, "clips": 0,
                         "first_real_s": t_real}
    elif t_real < rec["first_real_s"]:
        rec["first_real_s"] = t_real
    return rec


def _still_outside(machine: Any, el: str) -> bool:
    b = machine.sim.b
    return int(b.lamp_on[machine.net.lamp_index[el]]) in (1, -1)
