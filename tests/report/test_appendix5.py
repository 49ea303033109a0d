"""Appendix V: the calculator against the thesis's printed inputs and results,
and against closed forms on a run of ``pescara``.

The expected values are the thesis's own arithmetic redone here by hand
(plain floats, 1 BTU = 778.169 ft·lb), air properties against CoolProp's
real-fluid equation of state and the 1950s gas table, and, for a run, the
physics the patch must obey (energy conservation over a cycle, the polytropic
re-expansion of the compressor's clearance gas).
"""

from __future__ import annotations

import math

import CoolProp.CoolProp as CP
import pytest

from beac.analysis import air, appendix5
from beac.analysis.runs import RunResult, run_patch
from beac.engine.units import Q_

BTU = 1055.056 / 1.3558179483314004  # ft·lb per BTU (pint: 1 BTU = 1055.056 J)
PSI = 6894.757  # Pa


@pytest.fixture(scope="module")
def printed() -> dict[str, appendix5.Item]:
    return {it.key: it for it in appendix5.thesis_items()}


# (key, value worked by hand from the printed inputs, printed, differs from print)
HAND = [
    ("m_d", 14.0 * 144 * 5.73 * 14.95 / (53.3 * 530 * 12), 0.500, True),           # slip
    ("m_e", 0.0113 * 64.5 ** 0.7 * 10.84 * 0.979 / 12, 0.185, False),
    ("ratio", 0.185 / 0.500, 0.370, False),
    ("m_f_HV", 1.4 / 0.4 * 1530 * 144 * 0.979 * 1.80 / 12, 115500, True),          # A_E
    ("m_f", 115500 / (18200 * BTU), 0.00818, True),                                 # slip
    ("air_fuel", 0.185 / 0.00818, 22.7, True),                                      # slip
    ("fuel_rate", 0.00818 * 2 * 600 * 60, 589, False),
    ("gas_rate", 0.508 * 2 * 600 * 60, 36600, False),
    ("W_f", 2 * 50 * 17.5 / 12 + math.pi ** 2 * 0.1 * 10 * (17.5 / 12) ** 2 / 2, 153, True),
    ("Q_c", 0.5 * 53.3 * 530 * 0.1 / (0.4 * 0.3) * (4.85 ** (0.3 / 1.3) - 1), 5170, False),
    ("Q_e", 0.1 * 64.5 * 144 * 10.84 * 0.979 / 12 / (0.4 * 0.3) * (8.5 ** 0.3 - 1), 8000,
     True),
    ("Q_rej", 5170 + 8000 + 153, 13300, False),
    ("h_t", (49200 + 115500 - 13300) / (0.500 + 0.00818) / BTU, 382, True),        # slip
    ("AHP", 139 * BTU * 0.508 * 2 * 600 / 33000, 1200, True),                      # no follow
    ("W_e", 340 * 4320 * 0.979 / 24, 60000, False),
    ("W_c", 160 * 1440 * 5.73 / 24, 55200, True),                                   # slip
    ("discrepancy", 60000 - 55200 - 153, 4650, False),
    ("discrepancy_pct", 100 * 4647 / 60000, 6.6, True),                             # 7.7 %
]


@pytest.mark.parametrize(("key", "hand", "print_", "differs"), HAND, ids=[h[0] for h in HAND])
def test_each_item_from_the_printed_inputs(printed: dict[str, appendix5.Item], key: str,
                                           hand: float, print_: float, differs: bool) -> None:
    it = printed[key]
    assert it.value == pytest.approx(hand, rel=1e-9)
    assert it.printed == print_
    assert it.differs is differs
    # every difference beyond the print's rounding carries its reason, and only those
    assert bool(it.to_dict()["reason"]) is differs


def test_the_reasons_name_the_slip(printed: dict[str, appendix5.Item]) -> None:
    assert "A_E" in printed["m_f_HV"].reason and "115,700" in printed["m_f_HV"].reason
    assert "0.509" in printed["m_d"].reason
    assert "6,160" in printed["Q_e"].reason
    assert "7.7 %" in printed["discrepancy_pct"].reason


def test_air_against_the_gas_table_and_the_real_fluid() -> None:
    """h_o of 126.7 BTU/lb at 530 °R (Appendix V item 13, the gas table), T_t ≈ 1550 °R
    at h = 382 BTU/lb; the isentropic work against CoolProp's real-fluid EOS."""
    assert air.enthalpy(Q_(530, "degR")).to("BTU/lb").magnitude == pytest.approx(126.7, rel=3e-3)
    assert air.temperature_at(Q_(382, "BTU/lb")).to("degR").magnitude == pytest.approx(
        1550, rel=3e-3)
    # real fluid at 64.5 psia: s at 1550 °R, expand to 14.7 psia
    t1, p1, p2 = 1550 / 1.8, 64.5 * PSI, 14.7 * PSI
    s1 = CP.PropsSI("S", "T", t1, "P", p1, "Air")
    dh = CP.PropsSI("H", "T", t1, "P", p1, "Air") - CP.PropsSI("H", "P", p2, "S", s1, "Air")
    ours = air.isentropic_work(Q_(1550, "degR"), Q_(64.5, "psi"), Q_(14.7, "psi"))
    assert ours.to("J/kg").magnitude == pytest.approx(dh, rel=2e-3)
    # enthalpy differences against the real fluid at low pressure
    h = [CP.PropsSI("H", "T", t, "P", 1000.0, "Air") for t in (300.0, 1200.0)]
    ours_dh = air.enthalpy(Q_(1200, "K")) - air.enthalpy(Q_(300, "K"))
    assert ours_dh.to("J/kg").magnitude == pytest.approx(h[1] - h[0], rel=1e-4)


@pytest.fixture(scope="module")
def pescara() -> RunResult:
    return run_patch("pescara")


@pytest.fixture(scope="module")
def items(pescara: RunResult) -> dict[str, float]:
    return {it.key: it.value for it in appendix5.from_run(pescara)}


def test_run_fuel_energy_from_the_diagram_is_the_setting(items: dict[str, float]) -> None:
    """Eq. 8.2 on the run's burn (P_2 and Δx at the exact events) returns amplifier 6's
    setting Q_f = 44,000 ft·lb: the burn stops when ∫k/(k−1) P A_E ẋ dt reaches it."""
    assert items["m_f_HV"] == pytest.approx(44000.0, rel=1e-6)
    assert items["m_f"] == pytest.approx(44000.0 / (18200 * BTU), rel=1e-6)


def test_run_work_balance_closes(items: dict[str, float]) -> None:
    """Over a steady cycle ∮M ẍ dx = 0: engine work = compressor + bounce + friction work.
    The bounce gas is isentropic, so its loop encloses no area."""
    assert abs(items["W_b"]) < 1e-3 * items["W_e"]
    assert abs(items["discrepancy"]) < 1e-3 * items["W_e"]
    # friction: the run's own ∮F dx against eq. 12.2.5 on sinusoidal motion
    assert items["W_f_run"] == pytest.approx(items["W_f"], rel=0.01)


def test_run_intake_length_is_the_polytropic_re_expansion(pescara: RunResult,
                                                          items: dict[str, float]) -> None:
    """Delivery ends at the inner dead centre with P_d in y_min = x_min + c; the clearance
    gas re-expands at n_c to P_i at y_min (P_d/P_i)^(1/n_c); intake runs to y_max."""
    m = pescara.metrics()
    c = 1.24
    y_min, y_max = m["engine_clearance_in"] + c, m["engine_clearance_in"] + m["stroke_in"] + c
    y_open = y_min * 4.85 ** (1 / 1.30)
    assert items["Y_i"] == pytest.approx(y_max - y_open, rel=1e-6)
    m_d = 14.0 * 144 * 5.73 * (items["Y_i"] / 12) / (air.gas_constant().to(
        "ft*lbf/(lb*degR)").magnitude * 530)
    assert items["m_d"] == pytest.approx(m_d, rel=1e-9)
    assert items["frequency"] == pytest.approx(m["frequency_cpm"], rel=1e-4)  # 1 vs 3 cycles
    assert items["gas_rate"] == pytest.approx((items["m_d"] + items["m_f"]) * 2 *
                                              items["frequency"] * 60, rel=1e-9)


def test_run_exit_state_from_the_energy_balance(items: dict[str, float]) -> None:
    """Eq. 5.5.1 solved for h_t, then T_t on the same air: putting h_t back closes it."""
    q_rej = items["Q_c"] + items["Q_e"] + items["W_f_run"]
    h_t = (items["m_d_h_o"] + items["m_f_HV"] - q_rej) / (items["m_d"] + items["m_f"]) / BTU
    assert items["h_t"] == pytest.approx(h_t, rel=1e-9)
    assert air.enthalpy(Q_(items["T_t"], "degR")).to("BTU/lb").magnitude == pytest.approx(
        items["h_t"], rel=1e-9)
    ahp = items["w_s"] * BTU * (items["m_d"] + items["m_f"]) * 2 * items["frequency"] / 33000
    assert items["AHP"] == pytest.approx(ahp, rel=1e-9)


def test_a_run_that_does_not_oscillate_says_so() -> None:
    res = run_patch("pescara", until=0.5)
    with pytest.raises(ValueError, match="outer dead centres"):
        appendix5.from_run(res)
