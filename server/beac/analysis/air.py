"""Air as an ideal gas, with its heat capacity from CoolProp.

Appendix V reads the exit temperature and the isentropic work "from the
tables" (the gas tables of the 1950s: air as an ideal gas, enthalpy counted
from 0 °R).  The same quantities come here from CoolProp's ideal-gas heat
capacity of air (the Lemmon et al. air model), integrated numerically:

    h(T)  = c_p0(T_lo) T_lo + ∫_{T_lo}^{T} c_p0 dT
    s0(T) = ∫_{T_lo}^{T} c_p0 / T dT                      (plus a constant)
    s(T, P) = s0(T) − R ln(P / P_ref)

Below ``T_lo`` = 100 K the heat capacity of air is constant at 7/2 R to
0.3 % (rotation fully excited, vibration frozen), so the enthalpy counted
from absolute zero is ``c_p0(T_lo) T_lo`` there.  Everything is in SI inside;
the functions take and return pint quantities.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq

from ..engine.units import Q_

T_LO = 100.0
"""K: below this c_p0 is taken constant (7/2 R to 0.3 %)."""
T_HI = 2500.0
"""K: the top of the range the calculator inverts h(T) over."""


@lru_cache(maxsize=1)
def _coolprop() -> Any:
    try:
        import CoolProp.CoolProp as cp
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise RuntimeError("air properties need CoolProp: pip install coolprop") from exc
    return cp


def gas_constant() -> Any:
    """R of air, J/(kg K), from CoolProp's molar mass."""
    cp = _coolprop()
    r = cp.PropsSI("GAS_CONSTANT", "Air") / cp.PropsSI("M", "Air")
    return Q_(r, "J/(kg*K)")


@lru_cache(maxsize=1)
def _state() -> Any:
    cp = _coolprop()
    return cp, cp.AbstractState("HEOS", "Air")


def _cp0(t: float) -> float:
    """Ideal-gas c_p of air, J/(kg K) (independent of the density it is set at)."""
    cp, st = _state()
    st.update(cp.DmassT_INPUTS, 1e-3, t)
    return float(st.cp0mass())


@lru_cache(maxsize=1)
def _splines() -> tuple[Any, Any]:
    """Antiderivatives of c_p0 and c_p0/T from a cubic spline on a 5 K grid.

    c_p0 of air is smooth (a sum of Planck–Einstein terms); the spline's
    error against CoolProp is below 1e-7 relative, checked in the tests.
    """
    grid = np.arange(T_LO, T_HI + 5.0, 5.0)
    cp0 = np.array([_cp0(t) for t in grid])
    h = CubicSpline(grid, cp0).antiderivative()
    s0 = CubicSpline(grid, cp0 / grid).antiderivative()
    return h, s0


def _h(t: float) -> float:
    return _cp0(T_LO) * T_LO + float(_splines()[0](t))


def _s0(t: float) -> float:
    return float(_splines()[1](t))


def _kelvin(t: Any) -> float:
    return float(t.to("K").magnitude)


def enthalpy(t: Any) -> Any:
    """Enthalpy of air per unit mass, counted from 0 K (as the gas tables)."""
    return Q_(_h(_kelvin(t)), "J/kg")


def temperature_at(h: Any) -> Any:
    """The temperature at which air has enthalpy ``h`` (counted from 0 K)."""
    target = float(h.to("J/kg").magnitude)
    lo, hi = T_LO, T_HI
    if not _h(lo) <= target <= _h(hi):
        raise ValueError(f"enthalpy {h.to('BTU/lb'):.1f~} is outside air's range "
                         f"{T_LO:g}–{T_HI:g} K")
    t = brentq(lambda x: _h(x) - target, lo, hi, xtol=1e-9)
    return Q_(t, "K")


def isentropic_work(t1: Any, p1: Any, p2: Any) -> Any:
    """h1 − h2 for an isentropic expansion of air from (t1, p1) to p2."""
    r = float(gas_constant().magnitude)
    k1 = _kelvin(t1)
    ratio = float((p2 / p1).to("dimensionless").magnitude)
    if not ratio > 0:
        raise ValueError("pressures must be positive")
    target = _s0(k1) + r * math.log(ratio)
    t2 = brentq(lambda x: _s0(x) - target, T_LO, T_HI, xtol=1e-9)
    return Q_(_h(k1) - _h(t2), "J/kg")
