"""The free-piston circuits of sections 7 to 17 against closed forms, Appendix
IV's printed settings and the independent digital reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beac.analysis.reference import reference_for
from beac.analysis.runs import run_patch
from beac.engine.machine import Machine

W = 2 * np.pi


# -- diesel cycle (Figs. 16/17, eqs. 7.2, 8.1-8.3) ------------------------------------
@pytest.fixture(scope="module")
def diesel():
    return run_patch("fig16_diesel", until=3.0, sample_dt=2e-5)


def _cycle_points(res):
    """Points 1-4 of Fig. 17 from the relays' exact events in the second cycle."""
    ev = res.chunk.events
    m = res.machine
    x = lambda e: float(m.physical(e.signals, "x"))         # noqa: E731
    P = lambda e: float(m.physical(e.signals, "P_E"))       # noqa: E731
    t2 = next(e for e in ev if e.element == "Av" and e.value > 0 and e.t > 1.0)   # IDC
    t3 = next(e for e in ev if e.element == "R3" and e.kind == "relay" and e.value == 1
              and e.t > t2.t)                                                     # burn ends
    t4 = next(e for e in ev if e.element == "Rp" and e.value == 1 and e.t > t3.t)  # x = x_p
    t1 = [e for e in ev if e.element == "Rp" and e.value == 0 and e.t < t2.t][-1]  # port closes
    return t1, t2, t3, t4, x, P


def test_burn_stops_at_the_fuel_setting(diesel) -> None:
    m = diesel.machine
    burns = [e for e in diesel.chunk.events if e.element == "R3" and e.value == 1]
    assert len(burns) == 3
    for e in burns:
        assert float(m.physical(e.signals, "Q_fuel")) == pytest.approx(20000.0, rel=1e-6)


def test_diesel_heats_agree_with_eqs_8_1_to_8_3(diesel) -> None:
    t1, t2, t3, t4, x, P = _cycle_points(diesel)
    k, n, n1, A_E = 1.4, 1.3, 1.4, 0.979
    V = lambda e: A_E * x(e) / 12.0                         # noqa: E731  ft³
    P1, P2, P3 = P(t1) * 144, P(t2) * 144, P(t3) * 144       # lbf/ft²
    assert P(t1) == pytest.approx(30.0, rel=1e-9)             # port closure at P_p
    assert x(t1) == pytest.approx(15.0, abs=1e-7)             # ... and at x_p
    # polytropic compression and constant-pressure burn
    assert pytest.approx(P1 * (V(t1) / V(t2)) ** n, rel=1e-7) == P2
    assert pytest.approx(P2, rel=1e-9) == P3
    # eq. 8.2: Q_p = k/(k−1) P2 (V3 − V2) is the fuel energy the comparator let in
    Qp = k / (k - 1) * P2 * (V(t3) - V(t2))
    assert Qp == pytest.approx(20000.0, rel=1e-6)
    # eqs. 8.1, 8.3 against the heat of eqs. 7.2.2/7.2.6 integrated over the run's samples
    Qn = -(k - n) / ((k - 1) * (n - 1)) * P1 * V(t1) * ((V(t1) / V(t2)) ** (n - 1) - 1)
    Qn1 = -(k - n1) / ((k - 1) * (n1 - 1)) * P3 * V(t3) * ((V(t3) / V(t4)) ** (n1 - 1) - 1)
    t = diesel.times
    xs = diesel.channel("x") / 12 * A_E
    Ps = diesel.channel("P_E") * 144

    def heat(ta: float, tb: float, expo: float) -> float:
        sel = (t >= ta) & (t <= tb)
        return (k - expo) / (k - 1) * float(np.trapezoid(Ps[sel], xs[sel]))

    assert heat(t1.t, t2.t, n) == pytest.approx(Qn, rel=1e-4)
    assert Qn < 0                                           # heat leaves during compression
    assert Qn1 == 0.0                                       # n' = k: adiabatic expansion
    assert heat(t3.t, t4.t, n1) == pytest.approx(0.0, abs=1e-9)
    assert P(t4) * 144 == pytest.approx(P3 * (V(t3) / V(t4)) ** n1, rel=1e-7)


def test_burn_does_not_depend_on_the_clearance() -> None:
    """Section 7.2: a change in clearance does not change the fuel energy added."""
    for x0 in ("10.5 in", "11.5 in"):
        res = run_patch("fig16_diesel", {"x0": x0}, until=2.0, sample_dt=0.01)
        m = res.machine
        for e in (e for e in res.chunk.events if e.element == "R3" and e.value == 1):
            assert float(m.physical(e.signals, "Q_fuel")) == pytest.approx(20000.0, rel=1e-6)


# -- compressor (Figs. 18/19, eq. 9.3) -------------------------------------------------
@pytest.mark.parametrize("stroke", ["8.5 in", "7 in"])
def test_compressor_stays_between_intake_and_delivery(stroke: str) -> None:
    res = run_patch("fig18_compressor", {"A_stroke": stroke}, until=5.0, sample_dt=1e-3)
    P = res.channel("P_C")
    assert P.min() >= 14.0 - 1e-9 and P.max() <= 14.0 * 4.85 + 1e-9
    assert np.isclose(P.max(), 67.9) and np.isclose(P.min(), 14.0)
    ev = [e for e in res.chunk.events if e.element == "A7"]
    releases = np.array([e.t for e in ev if e.kind == "limit_release"])
    # delivery (clamp at P_d) and intake (clamp at P_i) end at the velocity reversals
    assert np.max(np.abs(releases - 0.5 * np.round(releases / 0.5))) < 1e-9
    assert len(releases) >= 8
    # between the clamps the compression is polytropic: P y^n_c = const from P_i
    y = res.channel("y")
    t = res.times
    hit = [e for e in ev if e.kind == "limit_lo"][1]     # delivery starts (−P_c at −P_d)
    y_d = float(-res.machine.physical(hit.signals, "y") * -1)
    y_ref = float(y[np.argmin(np.abs(t - 1.0))])          # outer dead centre at t = 1 s
    assert 67.9 * y_d ** 1.3 == pytest.approx(14.0 * y_ref ** 1.3, rel=1e-7)


# -- gas spring, the drift and the fixes (Figs. 20-22, sections 11, 17) -----------------
def test_gas_spring_conserves_P_z_k_over_50_cycles_without_relief() -> None:
    res = run_patch("fig20_gas_spring", {"P_o": "1 psi"}, until=50.0, sample_dt=0.005)
    inv = res.channel("P_b") * res.channel("z") ** 1.4
    assert np.max(np.abs(inv / inv[0] - 1)) < 1e-7


def test_gas_spring_relief_keeps_P_b_above_atmospheric() -> None:
    res = run_patch("fig20_gas_spring", until=5.0, sample_dt=1e-3)
    P = res.channel("P_b")
    assert P.min() >= 14.7 - 1e-9
    assert np.sum(np.isclose(P, 14.7)) > 50                 # the relief did act


def _odc_pressures(patch: str) -> np.ndarray:
    res = run_patch(patch, until=6.0, sample_dt=0.5)
    return res.channel("P_b")[::2]                          # t = 0, 1, ..., 6 s: z minimal


def test_maladjusted_multiplier_drifts_and_both_fixes_do_not() -> None:
    drift = np.abs(np.diff(_odc_pressures("fig22_gas_spring_drift")[:5])) / 400.0
    assert np.all(drift > 0.01)                             # several % a cycle (Fig. 22)
    for fix in ("fix1_funcgen_gas_spring", "fix2_one_quadrant_gas_spring"):
        fixed = np.abs(np.diff(_odc_pressures(fix)[1:6])) / 400.0
        assert np.max(fixed) * 100 < np.min(drift), fix


def test_fix2_has_the_mismatch_switched_on() -> None:
    m = Machine("fix2_one_quadrant_gas_spring")
    assert m.net.error_values(m.settings)["A11"]["gain_np"] == 0.01


# -- the whole machine ------------------------------------------------------------------
APPENDIX_IV_POTS = {"P14.1": "0.654", "P14.2": "0.639", "P14.3": "0.302", "P14.4": "0.0310",
                    "P15": "0.500", "P16": "0.480", "P1": "0.480", "P7": "0.480", "P10": "0.480",
                    "P13": "1.00"}


def test_pescara_pots_are_appendix_IV_settings_derived_from_the_data() -> None:
    pots = Machine("pescara").pot_values()
    for name, printed in APPENDIX_IV_POTS.items():
        decimals = len(printed.split(".")[1])
        assert abs(pots[name] - float(printed)) <= 2 * 10 ** -decimals, name
    # P14.2: 5.73·1440/(64.65·100)/2 = 0.6382, printed 0.639 (1.278/2): within one unit


def test_pescara_scaled_voltages_match_appendix_IV() -> None:
    m = Machine("pescara", mode="RESET")
    v = m.sim.signals()
    s = m.net.signal_index
    assert v[s["A16"]] == pytest.approx(37.2)               # x = 18.6 in at 0.5 in/V
    assert -v[s["A7"]] == pytest.approx(1.40)                # P̄_i
    assert -v[s["A10"]] == pytest.approx(14.65)              # P̄_b⁰
    assert -v[s["A19"]] - v[s["A16"]] == pytest.approx(2.48)  # c̄ (printed 2.46: 1.24/0.5 = 2.48)
    assert v[s["A20"]] - v[s["A16"]] == pytest.approx(-42.28)  # b̄
    ns = m.net.namespace()
    assert (ns["x_p"] / ns["alpha_x"]).to("V").magnitude == pytest.approx(21.68)
    assert (ns["P_d"] / ns["alpha_PC"]).to("V").magnitude == pytest.approx(6.79)
    # α_PE is doubled (see pescara.toml): P̄_p is 2.15/2 V
    assert -v[s["A1"]] == pytest.approx(2.15 / 2, rel=1e-3)


@pytest.fixture(scope="module")
def pescara_default():
    return run_patch("pescara", until=600.0)


def test_pescara_default_runs_steadily_near_the_thesis_stroke(pescara_default) -> None:
    m = pescara_default.metrics()
    assert m["state"] == "steady" and m["steady"] is True
    assert 17.0 < m["stroke_in"] < 18.0                    # thesis: 17.5 in
    assert 0.9 < m["engine_clearance_in"] < 1.2            # thesis: 1.10 in
    assert 500 < m["frequency_cpm"] < 650                  # thesis: 600
    assert m["engine_effective_stroke_in"] == pytest.approx(10.84 - m["engine_clearance_in"])
    assert m["compressor_clearance_in"] == pytest.approx(m["engine_clearance_in"] + 1.24)
    assert m["peak_engine_pressure_psia"] < 50 * 60        # inside ±50 V at 60 psi/V


@pytest.mark.parametrize("fuel", [42000, 43000, 43500, 44300, 44600, 45000])
def test_pescara_agrees_with_the_digital_reference(fuel: int) -> None:
    res = run_patch("pescara", {"fuel_energy": f"{fuel} ft*lbf"}, until=600.0)
    ref, data = reference_for(res.machine, 6.0)
    a, b = res.metrics(), ref.metrics(data)
    assert a["state"] == b["state"] == "steady"
    assert a["frequency_cpm"] == pytest.approx(b["frequency_cpm"], rel=1e-3)
    assert a["stroke_in"] == pytest.approx(b["stroke_in"], rel=1e-3)
    for k in ("engine_clearance_in", "compressor_clearance_in", "bounce_clearance_in"):
        assert abs(a[k] - b[k]) < 0.01, k
    # in fact they agree far closer than the brief asks
    assert a["stroke_in"] == pytest.approx(b["stroke_in"], rel=1e-6)


def test_part_load_lower_fuel_gives_shorter_slower_strokes_and_too_much_runs_away(
        pescara_default) -> None:
    default = pescara_default.metrics()
    lower = [run_patch("pescara", {"fuel_energy": f"{f} ft*lbf"}, until=600.0).metrics()
             for f in (40000, 36000)]
    strokes = [default["stroke_in"]] + [m["stroke_in"] for m in lower]
    freqs = [default["frequency_cpm"]] + [m["frequency_cpm"] for m in lower]
    assert all(m["state"] == "steady" for m in lower)
    assert strokes == sorted(strokes, reverse=True) and freqs == sorted(freqs, reverse=True)
    wild = run_patch("pescara", {"fuel_energy": "80000 ft*lbf"}, until=600.0)
    m = wild.metrics()
    assert m["state"] == "runaway" and m["steady"] is False
    for v in m.values():
        assert not (isinstance(v, float) and math.isnan(v))
    assert wild.to_json()["status"] in ("ok", "halted")


def test_pescara_gas_spring_drift_and_the_fixes_under_the_same_mismatch() -> None:
    ideal = run_patch("pescara", until=600.0).metrics()
    drifted = run_patch("pescara", {"A11.errors": "on"}, until=600.0).metrics()
    fix2 = run_patch("pescara_fix2", {"A11.errors": "on"}, until=600.0).metrics()
    fix1 = run_patch("pescara_fix1", until=600.0).metrics()
    # the drift moves the machine far from its ideal operating point ...
    assert abs(drifted["frequency_cpm"] - ideal["frequency_cpm"]) > 30
    # ... the fixes keep it within a percent
    for m in (fix1, fix2):
        assert m["state"] == "steady"
        assert m["frequency_cpm"] == pytest.approx(ideal["frequency_cpm"], rel=0.01)
        assert m["stroke_in"] == pytest.approx(ideal["stroke_in"], rel=0.01)
