"""Appendix V: engineering results worked out from a free-piston run.

The thesis turns the plotter's traces into frequency, stroke, air and fuel
masses, rates, heat rejected, exit temperature, air horsepower and a work
balance (Appendix V, items 1–15).  The formulas are the thesis's own
(eq. numbers in each item); quantities carry pint units throughout; air
properties come from :mod:`beac.analysis.air` (CoolProp) instead of the
1950s gas tables.

Two entry points:

* :func:`thesis_items` recomputes every item from the inputs Appendix V
  prints (the volts it read off its traces, its areas and constants) and
  sets each beside the printed value, with the reason where they differ by
  more than the print's rounding;
* :func:`from_run` computes the same items consistently from a run of a
  free-piston patch: each quantity read from the run's exact events (dead
  centres, the end of the burn, the compressor's valve limits) and its
  traces (the indicator-diagram areas, ∮F dx).

Signs: Appendix V states heat rejected and work as positive magnitudes; so
does this module.  Extensive results are per side and per cycle; rates
double them for the two pistons (section 4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..engine.units import Q_, parse_unit
from . import air
from .freepiston import last_cycles_window

HV_DEFAULT = Q_(18200.0, "BTU/lb")
"""Lower heating value of the fuel assumed in Appendix V, item 6."""
T_O_DEFAULT = Q_(530.0, "degR")
"""Ambient temperature of Appendix V, item 3."""
SIDES = 2
"""The thesis treats one piston; extensive rates are doubled (section 4)."""


@dataclass(frozen=True)
class Item:
    """One result of Appendix V."""

    key: str
    number: str
    name: str
    unit: str
    value: float
    equation: str
    inputs: str = ""
    printed: float | None = None
    tolerance: float | None = None
    """Half a unit in the last digit the thesis printed."""
    reason: str = ""
    """Why the recomputed value differs from the printed one (when it does)."""

    @property
    def differs(self) -> bool:
        if self.printed is None or self.tolerance is None:
            return False
        return abs(self.value - self.printed) > self.tolerance

    def to_dict(self) -> dict[str, Any]:
        return {"key": self.key, "item": self.number, "name": self.name, "unit": self.unit,
                "value": self.value, "equation": self.equation, "inputs": self.inputs,
                "printed": self.printed, "differs": self.differs,
                "reason": self.reason if self.differs else ""}


def _mag(q: Any, unit: str) -> float:
    return float(q.to(unit).magnitude)


# --- the formulas, each as the thesis writes it -----------------------------------------

def delivery(p_i: Any, a_c: Any, y_i: Any, r: Any, t_o: Any) -> Any:
    """m_d = P_i A_c Y_i / (R T_o), eq. 5.5.2."""
    return (p_i * a_c * y_i / (r * t_o)).to("lb")


def charge_545(p_t: Any, v_p: Any) -> Any:
    """m_e = 0.0113 P_t^0.7 V_p (P_t in psi, lb/ft³), eq. 5.4.5 (r = 0.95, γ_c = 1.30)."""
    return Q_(0.0113 * _mag(p_t, "psi") ** 0.7, "lb/ft**3") * v_p.to("ft**3")


def charge_543(v_p: Any, p_t: Any, p_o: Any, r_e: float, r_all: float, gamma_c: float,
               r: Any, t_o: Any) -> Any:
    """m_e = V_p P_t^(2−γ) (P_o r_e r_s r_d r_i)^(γ−1) / (R T_o r_e), eq. 5.4.3.

    With all four ratios equal to r it is eq. 5.4.4; ``r_all`` is the product
    r_e r_s r_d r_i.
    """
    pt, po = _mag(p_t, "lbf/ft**2"), _mag(p_o, "lbf/ft**2")
    pressure = pt ** (2 - gamma_c) * (po * r_all) ** (gamma_c - 1) / r_e
    return (v_p * Q_(pressure, "lbf/ft**2") / (r * t_o)).to("lb")


def fuel_energy_82(k: float, p_2: Any, dv: Any) -> Any:
    """m_f HV = Q_p = k/(k−1) P_2 (V_3 − V_2), eq. 8.2."""
    return (k / (k - 1) * p_2 * dv).to("ft*lbf")


def friction_1225(c: Any, v: Any, f: Any, s: Any) -> Any:
    """W_F = 2 C s + π² v f s² / 2: eq. 12.2.4 integrated over the motion 12.2.2.

    Eq. 12.2.5 as printed, 2Cs + 2π² f s²/4, has lost the viscous
    coefficient v; Appendix V uses it with v and without f.
    """
    return (2 * c * s + math.pi ** 2 * v * f * s ** 2 / 2).to("ft*lbf")


def compressor_heat_102(m_d: Any, r: Any, t_o: Any, k: float, n_c: float,
                        p_ratio: float) -> Any:
    """|Q_c| = m_d R T_o (k−n_c)/((k−1)(n_c−1)) [(P_d/P_L)^((n_c−1)/n_c) − 1], eq. 10.2."""
    factor = (k - n_c) / ((k - 1) * (n_c - 1)) * (p_ratio ** ((n_c - 1) / n_c) - 1)
    return (m_d * r * t_o * factor).to("ft*lbf")


def polytropic_heat_81(k: float, n: float, p_1: Any, v_1: Any, ratio: float) -> Any:
    """|Q| = (k−n)/((k−1)(n−1)) P_1 V_1 [ratio^(n−1) − 1], eqs. 8.1 and 8.3.

    ``ratio`` is the compression ratio V_1/V_2 of the process (eq. 8.1) or
    the expansion ratio V_4/V_3 (eq. 8.3, with P_3 V_3).  Zero when n = k.
    """
    if n == k:
        return Q_(0.0, "ft*lbf")
    return ((k - n) / ((k - 1) * (n - 1)) * p_1 * v_1 * (ratio ** (n - 1) - 1)).to("ft*lbf")


def exit_enthalpy(m_d: Any, h_o: Any, q_fuel: Any, q_rej: Any, m_f: Any) -> Any:
    """h_t from m_d h_o + m_f HV = (m_f + m_d) h_t + Q_rej, eq. 5.5.1."""
    return ((m_d * h_o + q_fuel - q_rej) / (m_d + m_f)).to("BTU/lb")


def air_horsepower(w_s: Any, m_total: Any, f: Any) -> Any:
    """AHP = w_s × (mass per stroke per side) × 2 sides × frequency (section 5.5)."""
    return (w_s * m_total * SIDES * f).to("hp")


# --- Appendix V from its own printed inputs -------------------------------------------

def thesis_items(hv: Any = HV_DEFAULT) -> list[Item]:
    """Every item of Appendix V recomputed from the inputs the thesis prints.

    Each item uses the printed inputs of that item (including the values the
    thesis carried forward from earlier items), so a slip in one item is
    stated there and does not spread.
    """
    r_t, t_o = Q_(53.3, "ft*lbf/(lb*degR)"), Q_(530.0, "degR")
    a_e, a_c = Q_(0.979, "ft**2"), Q_(5.73, "ft**2")
    f = Q_(600.0, "1/min")
    items: list[Item] = []

    def add(key: str, number: str, name: str, unit: str, q: Any, eq: str, inputs: str,
            printed: float, tol: float, reason: str = "") -> None:
        items.append(Item(key, number, name, unit, _mag(q, unit), eq, inputs, printed, tol,
                          reason))

    m_d = delivery(Q_(14.0, "psi"), a_c, Q_(14.95, "in"), r_t, t_o)
    add("m_d", "3", "compressor delivery per side per cycle", "lb", m_d, "5.5.2",
        "P_i 14.0 psia, A_c 5.73 ft², Ȳ_i 29.9 V = 14.95 in, R 53.3, T_o 530 °R",
        0.500, 0.0005,
        "arithmetic slip: the printed product (14.0)(144)(5.73)(14.95)/((53.3)(530)(12)) "
        "is 0.509 lb; items 5, 9, 11 and 13 carry 0.500 forward")
    v_p = (Q_(10.84, "in") * a_e).to("ft**3")
    add("m_e", "4", "engine charge per cycle (eq. 5.4.5)", "lb", charge_545(Q_(64.5, "psi"), v_p),
        "5.4.5", "P_t 64.5 psia, V_p = (10.84 in)(0.979 ft²) = 0.884 ft³", 0.185, 0.0005)
    add("m_e_544", "4", "engine charge per cycle (eq. 5.4.4, r = 0.95, γ_c = 1.30)", "lb",
        charge_543(v_p, Q_(64.5, "psi"), Q_(14.7, "psi"), 0.95, 0.95 ** 4, 1.30, r_t, t_o),
        "5.4.4", "as eq. 5.4.5 with P_o 14.7 psia, R 53.3, T_o 530 °R", 0.185, 0.0005)
    add("ratio", "5", "ratio of engine charge to compressor delivery", "dimensionless",
        Q_(0.185 / 0.500), "", "m_e 0.185 lb, m_d 0.500 lb", 0.370, 0.0005)
    q_fuel = fuel_energy_82(1.4, Q_(1530.0, "psi"), Q_(1.80, "in") * a_e)
    add("m_f_HV", "6", "fuel energy per cycle, m_f HV", "ft*lbf", q_fuel, "8.2",
        "k 1.4, P_2 51 V = 1530 psia, Δx 3.6 V = 1.80 in, A_E 0.979 ft²", 115500.0, 50.0,
        "A_E dropped: V_3 − V_2 = A_E Δx, but the print multiplies P_2 by Δx alone "
        "(1.8/12 ft), which gives 115,700 ft·lb")
    m_f = (Q_(115500.0, "ft*lbf") / hv).to("lb")
    add("m_f", "6", "fuel mass per cycle", "lb", m_f, "",
        "m_f HV 115,500 ft·lb, LHV 18,200 BTU/lb", 0.00818, 0.000005,
        "arithmetic slip: 115,500/((18,200)(778)) is 0.00816 lb")
    add("air_fuel", "7", "air–fuel ratio", "dimensionless", Q_(0.185 / 0.00818), "",
        "m_e 0.185 lb, m_f 0.00818 lb", 22.7, 0.05,
        "arithmetic slip: 0.185/0.00818 is 22.6")
    add("fuel_rate", "8", "fuel rate, both sides", "lb/hr",
        Q_(0.00818, "lb") * SIDES * f, "", "m_f 0.00818 lb, 2 sides, 600 cycles/min",
        589.0, 0.5)
    add("gas_rate", "9", "gas rate, both sides", "lb/hr", Q_(0.508, "lb") * SIDES * f, "",
        "m_d + m_f = 0.508 lb per stroke per side, 2 sides, 600 cycles/min", 36600.0, 50.0)
    w_f = friction_1225(Q_(50.0, "lbf"), Q_(0.1, "lbf*s/ft"), f, Q_(17.5, "in"))
    add("W_f", "10", "friction work per cycle", "ft*lbf", w_f, "12.2.5",
        "C 50 lbf, v 0.1 lbf·s/ft, f 600 cycles/min, s 17.5 in", 153.0, 0.5,
        "does not follow from its inputs: the printed expression, with s in inches in the "
        "viscous term and no f, gives 297 ft·lb; in consistent units eq. 12.2.4 over the "
        "motion 12.2.2 gives 2Cs + π²vfs²/2 = 156 ft·lb (eq. 12.2.5 as printed drops v)")
    q_c = compressor_heat_102(Q_(0.500, "lb"), r_t, t_o, 1.4, 1.3, 4.85)
    add("Q_c", "11", "heat lost by the compressor per cycle", "ft*lbf", q_c, "10.2",
        "m_d 0.500 lb, R 53.3, T_o 530 °R, k 1.4, n_c 1.3, P* 4.85 (exponent 0.231)",
        5170.0, 5.0,
        "the printed 5,170 is within 0.1 % of the expression (5,175); the printed formula's "
        "exponent n_c/(n_c−1) is a misprint for the (n_c−1)/n_c = 0.231 it uses")
    q_e = polytropic_heat_81(1.4, 1.3, Q_(64.5, "psi"), v_p, 8.5)
    add("Q_e", "12", "heat lost from the engine per cycle", "ft*lbf", q_e, "8.1",
        "k 1.4, n 1.3, P_1 64.5 psia, V_1 = (10.84 in)(0.979 ft²), V_1/V_2 8.5", 8000.0, 50.0,
        "does not follow from its inputs: the printed expression evaluates to 6,160 ft·lb; "
        "the expansion heat of eq. 8.3 is zero with n' = k = 1.4, so it cannot make up "
        "the rest")
    h_o = air.enthalpy(t_o)
    add("m_d_h_o", "13", "enthalpy of the air delivered, m_d h_o", "ft*lbf",
        Q_(0.500, "lb") * h_o, "5.5.1",
        f"m_d 0.500 lb, h_o at 530 °R from CoolProp ({_mag(h_o, 'BTU/lb'):.1f} BTU/lb; "
        "the thesis's table: 126.7)", 49200.0, 50.0,
        "arithmetic slip: (0.500)(778)(126.7) is 49,290 ft·lb; the library's h_o is "
        "0.2 BTU/lb above the table's")
    add("Q_rej", "13", "heat rejected per cycle, Q_c + Q_e + W_f", "ft*lbf",
        Q_(5170.0 + 8000.0 + 153.0, "ft*lbf"), "5.5.1", "Q_c 5,170, Q_e 8,000, W_f 153 ft·lb",
        13300.0, 50.0)
    h_t = exit_enthalpy(Q_(0.500, "lb"), Q_(49200.0, "ft*lbf") / Q_(0.500, "lb"),
                        Q_(115500.0, "ft*lbf"), Q_(13300.0, "ft*lbf"), Q_(0.00818, "lb"))
    add("h_t", "13", "enthalpy of the exit gas", "BTU/lb", h_t, "5.5.1",
        "m_d h_o 49,200, m_f HV 115,500, Q_rej 13,300 ft·lb, m_d + m_f 0.508 lb", 382.0, 0.5,
        "arithmetic slip: 151,400/((778)(0.508)) is 383.1 BTU/lb")
    add("T_t", "13", "temperature of the exit gas", "degR",
        air.temperature_at(Q_(382.0, "BTU/lb")), "",
        "h_t 382 BTU/lb, air from CoolProp (thesis: 'from the tables')", 1550.0, 5.0,
        "a different table: CoolProp's ideal-gas air reaches 382 BTU/lb at 1547 °R")
    w_s = air.isentropic_work(Q_(1550.0, "degR"), Q_(64.5, "psi"), Q_(14.7, "psi"))
    add("w_s", "14", "isentropic work to ambient", "BTU/lb", w_s, "",
        "from 1550 °R at P_t 64.5 psia to P_o 14.7 psia, air from CoolProp", 139.0, 0.5,
        "a different table or end state: the thesis does not say which gas table or exit "
        "pressure it used; air expanded isentropically from 1550 °R, 64.5 psia to "
        "14.7 psia gives 130 BTU/lb")
    add("AHP", "14", "air horsepower, both sides", "hp",
        air_horsepower(Q_(139.0, "BTU/lb"), Q_(0.508, "lb"), f), "",
        "w_s 139 BTU/lb, 0.508 lb per stroke per side, 2 sides, 600 cycles/min", 1200.0, 50.0,
        "does not follow from its inputs: (139)(778)(0.508)(2)(600) ft·lb/min over "
        "33,000 is 2,000 hp; the printed expression multiplies by 60 and divides by "
        "330,000, which gives neither")
    vx = Q_(1 / 24, "ft")
    add("W_e", "15", "engine work per cycle (diagram area)", "ft*lbf",
        Q_(340.0 * 4320.0, "lbf/ft**2") * a_e * vx, "",
        "area 340 V², α_PE 4320 psf/V, A_E 0.979 ft², α_x 1/24 ft/V", 60000.0, 500.0)
    add("W_c", "15", "compressor work per cycle (diagram area)", "ft*lbf",
        Q_(160.0 * 1440.0, "lbf/ft**2") * a_c * vx, "",
        "area 160 V², α_PC 1440 psf/V, A_c 5.73 ft², α_x 1/24 ft/V", 55200.0, 50.0,
        "arithmetic slip: (160)(1440)(5.73)/24 is 55,010 ft·lb")
    add("discrepancy", "15", "work balance, W_e − W_c − W_f", "ft*lbf",
        Q_(60000.0 - 55200.0 - 153.0, "ft*lbf"), "", "W_e 60,000, W_c 55,200, W_f 153 ft·lb",
        4650.0, 5.0)
    add("discrepancy_pct", "15", "work balance discrepancy, % of W_e", "percent",
        Q_(100 * 4647.0 / 60000.0, "percent"), "16.1", "4,650 of 60,000 ft·lb", 6.6, 0.05,
        "section 16 gives 6.6 %, but 4,650/60,000 is 7.7 %")
    return items


# --- Appendix V from a run --------------------------------------------------------------

@dataclass
class RunInputs:
    """What Appendix V reads off a free-piston run, in physical units."""

    frequency: Any
    stroke: Any
    x_min: Any
    x_max: Any
    y_intake: Any
    p_2: Any
    dx_burn: Any
    x_burn_end: Any
    w_e: Any
    w_c: Any
    w_b: Any
    w_f_run: Any
    window_real_s: tuple[float, float]
    data: dict[str, Any] = field(default_factory=dict)


def _last_cycle(run: Any) -> tuple[float, float]:
    """Computer times of the last two outer dead centres (the velocity relay's events)."""
    win = last_cycles_window(run.chunk.events, 1)
    if win is None:
        raise ValueError("the run has fewer than two outer dead centres: run it longer or "
                         "pick settings that oscillate")
    return win


def _events_in(run: Any, t0: float, t1: float) -> list[Any]:
    return [e for e in run.chunk.events if t0 <= e.t <= t1 and e.signals is not None]


def _loop_integral(t: np.ndarray, f: np.ndarray, x: np.ndarray, t0: float, t1: float) -> float:
    """∮ f dx over one cycle t0..t1 from the sampled traces (trapezoids)."""
    sel = (t >= t0) & (t <= t1)
    fs, xs = f[sel], x[sel]
    return float(np.sum(0.5 * (fs[1:] + fs[:-1]) * np.diff(xs)))


def run_inputs(run: Any) -> RunInputs:
    m = run.machine
    ns = m.net.namespace(m.settings)
    ch = m.channels
    t0, t1 = _last_cycle(run)
    alpha_t = float(ns.alpha_t)
    xi = ch["x"]

    def x_at(e: Any) -> Any:
        return Q_(float(e.signals[xi.signal] * xi.factor), parse_unit(xi.unit))

    evs = _events_in(run, t0, t1)
    idc = [e for e in evs if e.element == "Av" and e.kind == "comparator" and e.value > 0]
    if not idc:
        raise ValueError("no inner dead centre in the last cycle")
    e_idc = idc[0]
    burn_end = [e for e in evs if e.element == "R3" and e.kind == "relay" and e.value == 1
                and e.t > e_idc.t]
    pe = ch["P_E"]
    p_2 = Q_(float(e_idc.signals[pe.signal] * pe.factor), parse_unit(pe.unit))
    x_idc = x_at(e_idc)
    x_end = x_at(burn_end[0]) if burn_end else x_idc
    # intake: A7 held at −P_i (its high limit) from the valve opening until the
    # velocity reverses (outer dead centre, the end of the cycle)
    intake = [e for e in evs if e.element == "A7" and e.kind == "limit_hi"]
    last_odc = [e for e in run.chunk.events if abs(e.t - t1) < 1e-12 and e.element == "Av"]
    x_odc = x_at(last_odc[0])
    y_i = (x_odc - x_at(intake[-1])) if intake else Q_(0.0, "in")
    x_min = x_idc
    times = run.times
    x_ft = run.channel("x") * Q_(1, parse_unit(xi.unit)).to("ft").magnitude

    def loop(name: str) -> float:
        c = ch[name]
        per = Q_(1, parse_unit(c.unit)).to("lbf/ft**2").magnitude if c.unit == "psi" else 1.0
        return _loop_integral(times, run.channel(name) * per, x_ft, t0, t1)

    a_e, a_c, a_b = (ns[n].to("ft**2").magnitude for n in ("A_E", "A_C", "A_b"))
    w_e = loop("P_E") * a_e
    w_c = -loop("P_C") * a_c
    w_b = loop("P_b") * a_b
    w_f = abs(_loop_integral(times, run.channel("F_F"), x_ft, t0, t1))
    period_real = (t1 - t0) / alpha_t
    return RunInputs(
        frequency=Q_(1.0 / period_real, "1/s"), stroke=x_odc - x_min, x_min=x_min,
        x_max=x_odc, y_intake=y_i, p_2=p_2, dx_burn=x_end - x_idc, x_burn_end=x_end,
        w_e=Q_(w_e, "ft*lbf"), w_c=Q_(w_c, "ft*lbf"), w_b=Q_(w_b, "ft*lbf"),
        w_f_run=Q_(w_f, "ft*lbf"), window_real_s=(t0 / alpha_t, t1 / alpha_t),
        data={n: ns[n] for n in ("A_E", "A_C", "A_b", "x_p", "c", "b", "P_t", "P_p", "P_i",
                                 "P_d", "P_o", "P_ratio", "C", "v", "n", "n_prime", "n_c",
                                 "k", "fuel_energy") if n in ns.values})


def from_run(run: Any, *, hv: Any = HV_DEFAULT, t_o: Any = T_O_DEFAULT,
             r_port: float = 0.95, gamma_c: float | None = None) -> list[Item]:
    """Appendix V, items 1–15, from a run of a free-piston patch."""
    ri = run_inputs(run)
    d = ri.data
    r = air.gas_constant()
    k = float(d["k"].magnitude)
    n = float(d["n"].magnitude)
    n_prime = float(d["n_prime"].magnitude)
    n_c = float(d["n_c"].magnitude)
    gamma_c = n_c if gamma_c is None else gamma_c
    p_ratio = float(d["P_ratio"].magnitude)
    a_e, a_c = d["A_E"], d["A_C"]
    items: list[Item] = []

    def add(key: str, number: str, name: str, unit: str, q: Any, eq: str,
            inputs: str = "") -> Any:
        items.append(Item(key, number, name, unit, _mag(q, unit), eq, inputs))
        return q

    f = add("frequency", "1", "frequency", "1/min", ri.frequency, "",
            "last cycle, between outer dead centres")
    s = add("stroke", "2", "stroke", "in", ri.stroke, "")
    add("engine_clearance", "2", "engine clearance", "in", ri.x_min, "")
    add("compressor_clearance", "2", "compressor clearance", "in", ri.x_min + d["c"], "4.2")
    add("bounce_clearance", "2", "bounce clearance", "in", d["b"] - ri.x_max, "4.3")
    add("effective_stroke", "2", "engine effective stroke", "in", d["x_p"] - ri.x_min, "")
    add("Y_i", "3", "compressor intake length", "in", ri.y_intake, "",
        "intake valve (A7 at −P_i) open to the outer dead centre")
    m_d = add("m_d", "3", "compressor delivery per side per cycle", "lb",
              delivery(d["P_i"], a_c, ri.y_intake, r, t_o), "5.5.2")
    v_p = (a_e * d["x_p"]).to("ft**3")
    p_t, p_o = d["P_t"], d["P_o"]
    r_e = float((p_t / d["P_p"]).to("dimensionless").magnitude)
    r_i = float((d["P_i"] / p_o).to("dimensionless").magnitude)
    r_sd = float((d["P_p"] / d["P_d"]).to("dimensionless").magnitude)
    m_e = add("m_e", "4", "engine charge per cycle (eq. 5.4.3, the patch's pressures)", "lb",
              charge_543(v_p, p_t, p_o, r_e, r_e * r_sd * r_i, gamma_c, r, t_o), "5.4.3",
              f"r_e {r_e:.3f}, r_s r_d {r_sd:.3f}, r_i {r_i:.3f}, γ_c {gamma_c:g}")
    add("m_e_545", "4", "engine charge per cycle (eq. 5.4.5)", "lb", charge_545(p_t, v_p),
        "5.4.5", f"r = {r_port:g}, γ_c = 1.30")
    add("ratio", "5", "ratio of engine charge to compressor delivery", "dimensionless",
        m_e / m_d, "")
    q_fuel = add("m_f_HV", "6", "fuel energy per cycle from the diagram, m_f HV", "ft*lbf",
                 fuel_energy_82(k, ri.p_2, a_e * ri.dx_burn), "8.2",
                 f"P_2 {_mag(ri.p_2, 'psi'):.0f} psia, Δx {_mag(ri.dx_burn, 'in'):.3f} in")
    m_f = add("m_f", "6", "fuel mass per cycle", "lb", (q_fuel / hv).to("lb"), "",
              f"LHV {_mag(hv, 'BTU/lb'):g} BTU/lb")
    add("air_fuel", "7", "air–fuel ratio", "dimensionless", m_e / m_f, "")
    add("fuel_rate", "8", "fuel rate, both sides", "lb/hr", m_f * SIDES * f, "")
    m_tot = m_d + m_f
    add("gas_rate", "9", "gas rate, both sides", "lb/hr", m_tot * SIDES * f, "")
    add("W_f_run", "10", "friction work per cycle, ∮F dx of the run", "ft*lbf", ri.w_f_run,
        "12.2.3")
    add("W_f", "10", "friction work per cycle, eq. 12.2.5 (sinusoidal motion)",
              "ft*lbf", friction_1225(d["C"], d["v"], f, s), "12.2.5")
    q_c = add("Q_c", "11", "heat lost by the compressor per cycle", "ft*lbf",
              compressor_heat_102(m_d, r, t_o, k, n_c, p_ratio), "10.2")
    q_n = polytropic_heat_81(k, n, d["P_p"], v_p, float((d["x_p"] / ri.x_min).magnitude))
    v_3 = a_e * ri.x_burn_end
    q_n1 = polytropic_heat_81(k, n_prime, ri.p_2, v_3,
                              float((d["x_p"] / ri.x_burn_end).to("dimensionless").magnitude))
    q_e = add("Q_e", "12", "heat lost from the engine per cycle", "ft*lbf", q_n + q_n1,
              "8.1, 8.3", f"compression {_mag(q_n, 'ft*lbf'):.0f}, expansion "
              f"{_mag(q_n1, 'ft*lbf'):.0f} ft·lb")
    h_o = air.enthalpy(t_o)
    add("m_d_h_o", "13", "enthalpy of the air delivered, m_d h_o", "ft*lbf", m_d * h_o,
        "5.5.1", f"h_o {_mag(h_o, 'BTU/lb'):.1f} BTU/lb at {_mag(t_o, 'degR'):g} °R")
    q_rej = add("Q_rej", "13", "heat rejected per cycle, Q_c + Q_e + W_f (run)", "ft*lbf",
                q_c + q_e + ri.w_f_run, "5.5.1")
    h_t = add("h_t", "13", "enthalpy of the exit gas", "BTU/lb",
              exit_enthalpy(m_d, h_o, q_fuel, q_rej, m_f), "5.5.1")
    t_t = add("T_t", "13", "temperature of the exit gas", "degR", air.temperature_at(h_t), "")
    w_s = add("w_s", "14", "isentropic work to ambient", "BTU/lb",
              air.isentropic_work(t_t, p_t, p_o), "",
              f"from P_t {_mag(p_t, 'psi'):g} to P_o {_mag(p_o, 'psi'):g} psia")
    add("AHP", "14", "air horsepower, both sides", "hp",
        air_horsepower(w_s, m_tot, f), "")
    add("W_e", "15", "engine work per cycle, ∮P_E A_E dx", "ft*lbf", ri.w_e, "")
    add("W_c", "15", "compressor work per cycle, −∮P_C A_C dx", "ft*lbf", ri.w_c, "")
    add("W_b", "15", "bounce work per cycle, ∮P_b A_b dx", "ft*lbf", ri.w_b, "")
    disc = ri.w_e - ri.w_c - ri.w_b - ri.w_f_run
    add("discrepancy", "15", "work balance, W_e − W_c − W_b − W_f", "ft*lbf", disc, "")
    add("discrepancy_pct", "15", "work balance discrepancy, % of W_e", "percent",
        (disc / ri.w_e).to("percent"), "")
    return items


def as_dict(items: list[Item]) -> dict[str, dict[str, Any]]:
    return {it.key: it.to_dict() for it in items}
