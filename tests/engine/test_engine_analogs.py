"""The engine analogs of sections 6.3 to 6.5 against their own invariants
and against an independent solver (scipy's solve_ivp on eq. 6.2.6)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from beac.analysis.runs import run_patch
from beac.engine.machine import Machine


def _free_phase_invariant(res, k: float, p_p_psi: float) -> np.ndarray:
    """P x^k / (P_p x_p^k) − 1 on every sample where amplifier 1 integrates."""
    x = res.channel("x")            # in
    P = res.channel("P_E")          # psi
    free = x < 15.0 - 1e-9          # the IC relay holds P = P_p while x > x_p = 15 in
    return P[free] * x[free] ** k / (p_p_psi * 15.0 ** k) - 1.0


@pytest.mark.parametrize("p_p", [20.0, 30.0, 45.0])
def test_isentropic_P_x_k_constant_over_50_cycles(p_p: float) -> None:
    """Eq. 6.3.1: P_E x^k = const, to 1e-7, for several ICs as in Fig. 10."""
    res = run_patch("fig09_isentropic", {"P_p": f"{p_p} psi"}, until=50.0, sample_dt=0.001)
    assert res.chunk.status == "ok"
    dev = _free_phase_invariant(res, 1.4, p_p)
    assert dev.size > 10000
    assert np.max(np.abs(dev)) < 1e-7
    assert not res.machine.lamps or all(v is None for v in res.machine.lamps.values())
    # 50 releases and 50 pull-ins of the IC relay, one each per cycle
    relay = [e for e in res.chunk.events if e.element == "Rp"]
    assert len(relay) in (99, 100)


def _pressure_each_cycle(assign: dict[str, object]) -> np.ndarray:
    """P_E at the outer dead centre (t = 0, 1, 2, ... s) for 20 cycles."""
    res = run_patch("fig09_isentropic", assign, until=20.0, sample_dt=0.5)
    return res.channel("P_E")[::2]


def test_multiplier_mismatch_makes_P_drift_and_the_IC_relay_wipes_it_out() -> None:
    """Section 6.3: a 1 % quadrant mismatch in A2 stops P returning to its start,
    cycle after cycle; with the IC relay active the error is wiped out every
    cycle (section 16.2)."""
    no_relay = {"x_p": "25 in"}                    # comparator threshold out of reach
    ideal = _pressure_each_cycle(no_relay)
    assert np.max(np.abs(ideal - ideal[0])) < 1e-7 * ideal[0]
    drift = _pressure_each_cycle({**no_relay, "A2.errors": "on"})
    steps = np.diff(drift)
    assert abs(drift[1] - drift[0]) > 1e-3 * drift[0]       # does not return after one cycle
    assert np.all(np.sign(steps) == np.sign(steps[0]))        # and keeps going the same way
    assert abs(drift[-1] - drift[0]) > 10 * abs(drift[1] - drift[0])
    wiped = _pressure_each_cycle({"A2.errors": "on"})         # IC relay at x_p = 15 in
    assert np.max(np.abs(wiped[1:] - wiped[1])) < 1e-9 * wiped[1]
    assert wiped[1] == pytest.approx(30.0, rel=1e-12)         # held at P_p at the ODC


def test_polytropic_invariant_and_heat_integral_returns_to_zero() -> None:
    """Eq. 6.4.2 (P x^n = const) and eq. 6.4.3 (∮ dQ/dt dt = 0 every cycle)."""
    res = run_patch("fig12_polytropic", until=20.0, sample_dt=0.25)
    dev = _free_phase_invariant(res, 1.3, 30.0)
    assert np.max(np.abs(dev)) < 1e-7
    Q = res.channel("Q")
    t = res.times
    whole = np.isclose(t % 1.0, 0.0, atol=1e-12)
    assert np.ptp(Q) > 1000.0                                  # ft·lbf flow in and out
    # back to zero every cycle: what is left is the integration error, 1e-10 a cycle
    assert np.max(np.abs(np.diff(Q[whole]))) < 1e-9 * np.ptp(Q)
    assert np.max(np.abs(Q[whole])) < 1e-8 * np.ptp(Q)


def test_nonpolytropic_matches_an_independent_solution_of_eq_6_2_6() -> None:
    """Section 6.5: dQ/dt = −5000 ft·lbf/s.  The free phase of one cycle, from
    the IC relay's release (x = x_p, P = P_p) to its next pull-in, solved
    again in physical units with scipy, and the ∫dQ ramp."""
    res = run_patch("fig14_nonpolytropic", until=3.0, sample_dt=0.001)
    w = 2 * np.pi
    x0, A = 10.5 / 12, 8.5 / 12                               # ft
    k, A_E, dQ = 1.4, 0.979, -5000.0
    t_rel = np.arccos((15.0 - 10.5) / 8.5) / w                # x falls through x_p
    t_pull = 1.0 - t_rel

    def rhs(t: float, P: np.ndarray) -> np.ndarray:
        x = x0 + A * np.cos(w * t)
        xd = -A * w * np.sin(w * t)
        return np.array([((k - 1) / A_E * dQ - k * P[0] * xd) / x])

    ref = solve_ivp(rhs, (t_rel, t_pull), [30.0 * 144.0], rtol=1e-12, atol=1e-9,
                    dense_output=True, method="DOP853")
    t = res.times
    sel = (t > t_rel + 1e-6) & (t < t_pull - 1e-6)
    P_ref = ref.sol(t[sel])[0] / 144.0
    assert np.max(np.abs(res.channel("P_E")[sel] - P_ref)) < 1e-6 * np.max(P_ref)
    # the cycle does not close: P at the pull-in differs from P_p (Fig. 15's step)
    assert abs(ref.y[0, -1] / 144.0 - 30.0) > 0.5
    # Q is a ramp: Q(t) = dQ/dt · t
    assert np.max(np.abs(res.channel("Q") - dQ * t)) < 1e-6 * abs(dQ * t[-1])
    # net negative work: ∮ P dV < 0 over the free phase from x_p back to x_p
    x = 12 * (x0 + A * np.cos(w * t[sel]))
    P = res.channel("P_E")[sel]
    work = np.trapezoid(P * 144.0, x / 12 * A_E)
    assert work < 0


def test_fig09_overload_free_with_thesis_scaling() -> None:
    """With the default IC the isentropic analog stays inside ±50 V everywhere."""
    m = Machine("fig09_isentropic")
    m.run_until(5.0)
    assert all(v is None for v in m.lamps.values())
