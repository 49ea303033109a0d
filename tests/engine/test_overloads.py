"""Overloads seen in every cycle, and the ``overloaded`` state (issue 15, item 1).

The numbers the tests hold the engine to come from outside it: the digital
reference (what each amplifier would have to give if it had no glow tube) and
the closed form of the damped spring–mass system.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from beac.analysis.reference import FreePistonData, run_reference
from beac.analysis.runs import run_patch
from beac.engine.integrate import SolverOptions
from beac.engine.machine import Machine
from beac.jobs.points import compiled, run_point


def _reference_demand(fuel: float) -> dict[str, float]:
    """Peak volts A3 and A14 would need in the machine's own last cycles, from the
    digital reference and Appendix IV's scaling (α_PE = 60 psi/V, α_ẋ = 2 ft/s/V,
    α_ẍ = 100 ft/s²/V): A3 = n P̄_E ẋ̄ / 10, A14 = ẍ̄."""
    m = Machine("pescara", mode="RESET")
    m.assign({"fuel_energy": f"{fuel} ft*lbf"})
    d = FreePistonData.from_namespace(m.net.namespace(m.settings))
    s = run_reference(d, 12.0, sample_dt=1e-5).samples
    sel = s["t"] > 10.0
    v = np.gradient(s["x_in"] / 12.0, s["t"])
    acc = 144.0 * (d.A_E * s["P_E_psia"] + d.A_C * s["P_C_psia"] - d.A_b * s["P_b_psia"]) / d.M
    n = np.where(v > 0, d.n_prime, d.n)
    return {"A3": float(np.max(np.abs(n * s["P_E_psia"] / 60.0 * v / 2.0 / 10.0)[sel])),
            "A14": float(np.max(np.abs(acc[sel])) / 100.0)}


@pytest.fixture(scope="module")
def at_46000():
    return run_patch("pescara", {"fuel_energy": "46000 ft*lbf"}, until_real=12)


def test_46000_is_overloaded_naming_the_amplifiers_the_reference_puts_past_50_V(
        at_46000) -> None:
    demand = _reference_demand(46000)
    assert demand["A3"] > 55 and demand["A14"] > 55          # the machine needs ~63 V
    m = at_46000.metrics()
    assert m["state"] == "overloaded" and m["steady"] is False
    assert m["overloaded_amplifiers"] == "A3, A14"
    for amp in ("A3", "A14"):
        rec = m["overloads_in_cycles"][amp]
        assert rec["clipped"] and rec["peak_v"] == pytest.approx(51.0)
        assert rec["first_real_s"] >= m["analysed_from_real_s"]
        assert rec["clips"] >= 3                              # once in each analysed cycle


def test_every_cycle_has_its_overload_event_not_only_the_first(at_46000) -> None:
    ev = [e for e in at_46000.chunk.events if e.kind == "overload" and e.element == "A3"]
    odc = [e for e in at_46000.chunk.events
           if e.element == "Av" and e.kind == "comparator" and e.value < 0]
    # one excursion per cycle: as many as there are outer dead centres, give or take one
    assert abs(len(ev) - len(odc)) <= 1 and len(ev) > 100
    lamps = at_46000.machine.lamps
    assert lamps["A3"] == pytest.approx(ev[0].t)             # the lamp keeps its first time


def test_44000_is_steady_with_no_amplifier_overloaded_in_its_cycles() -> None:
    demand = _reference_demand(44000)
    assert max(demand.values()) < 45
    m = run_patch("pescara", {"fuel_energy": "44000 ft*lbf"}, until_real=12).metrics()
    assert m["state"] == "steady"
    assert m["overloads_in_cycles"] == {} and m["overloaded_amplifiers"] == ""
    assert m["overloads_real_s"]           # the start-up overshoot still lit a lamp


def test_50000_is_overloaded_not_transient() -> None:
    run = run_patch("pescara", {"fuel_energy": "50000 ft*lbf"}, until_real=12)
    m = run.metrics()
    assert m["state"] == "overloaded"
    assert {"A1", "A3", "A14"} <= set(m["overloads_in_cycles"])
    # the engine pressure sits on the glow tube (51 V at 60 psi/V): clipped there at inner
    # dead centres, and in the cycles analysed past the linear range (50 V) and never past
    # the tube.  (Clipped, the cycles do not repeat: which of them reach the tube depends
    # on rounding, so the last three need not.)
    pe = run.machine.channels["P_E"]
    idc = [abs(e.signals[pe.signal]) for e in run.chunk.events
           if e.element == "Av" and e.kind == "comparator" and e.value > 0]
    assert max(idc) == pytest.approx(51.0, abs=1e-9)
    assert 50 * 60.0 < m["peak_engine_pressure_psia"] <= 51 * 60.0 * (1 + 1e-12)


def test_a_piston_at_its_head_is_runaway_and_unclipped_it_is_the_references_cycle() -> None:
    # clipped, the engine pressure cannot stop the piston: it reaches the head (the
    # divider's divisor x reaches zero) and the run halts
    clipped = run_patch("pescara", {"fuel_energy": "80000 ft*lbf"}, until_real=12)
    assert clipped.chunk.status == "halted" and "divisor" in clipped.chunk.message
    m = clipped.metrics()
    assert m["state"] == "runaway" and m["overloads_in_cycles"]
    # with ideal amplifiers the same settings run the digital reference's cycle
    ideal = run_patch("pescara", {"fuel_energy": "80000 ft*lbf", "unclipped": "on"},
                      until_real=12)
    ref_d = FreePistonData.from_namespace(ideal.machine.net.namespace(ideal.machine.settings))
    r = run_reference(ref_d, 12.0).metrics(ref_d)
    a = ideal.metrics()
    assert r["state"] == a["state"] == "steady"
    assert a["frequency_cpm"] == pytest.approx(r["frequency_cpm"], rel=1e-6)
    assert a["overloads_in_cycles"]          # listed: the volts a BEAC would have needed


def test_a_sweep_point_sees_the_same_overloads_as_a_run(at_46000) -> None:
    patch, net = compiled("pescara", None)
    res = run_point(patch, net, {"fuel_energy": "46000 ft*lbf"}, 1200.0)
    a, b = res["metrics"], at_46000.metrics()
    assert res["state"] == "overloaded"
    assert a["overloaded_amplifiers"] == b["overloaded_amplifiers"]
    assert a["frequency_cpm"] == pytest.approx(b["frequency_cpm"], rel=1e-12)


def test_unclipped_mass_spring_follows_the_closed_form_past_50_V() -> None:
    # ξ0 = 5 ft at 0.05 ft/V is 100 V: impossible with glow tubes, exact without them
    res = run_patch("fig06_mass_spring", {"xi0": "5 ft", "unclipped": "on"}, until=12.0)
    t = res.times
    w0, zeta_w = 2 * math.pi, 0.2
    wd = math.sqrt(w0 ** 2 - zeta_w ** 2)
    xi = 5.0 * np.exp(-zeta_w * t) * (np.cos(wd * t) + zeta_w / wd * np.sin(wd * t))
    assert np.max(np.abs(res.channel("xi") - xi)) < 1e-7
    # every excursion past ±2.5 ft (50 V) is one overload event of A3
    fine = np.linspace(0.0, 12.0, 2_000_001)
    xf = 5.0 * np.exp(-zeta_w * fine) * (np.cos(wd * fine) + zeta_w / wd * np.sin(wd * fine))
    outside = np.abs(xf) > 2.5
    starts = int(np.count_nonzero(outside[1:] & ~outside[:-1])) + int(outside[0])
    ev = [e for e in res.chunk.events if e.kind == "overload" and e.element == "A3"]
    assert len(ev) == starts - int(outside[0]) and starts > 4
    with pytest.raises(Exception, match="outside the glow tubes' clip \\[-51, 51\\] V"):
        run_patch("fig06_mass_spring", {"xi0": "5 ft"}, until=1.0)


def test_an_overload_lamp_costs_no_step() -> None:
    """A lamp's crossing changes no derivative, so it is logged where it lies, inside the
    step, and the step goes on.  Fig. 6 is linear: released from 3 ft instead of 1 ft it
    runs the same solution three times larger, its three amplifiers past ±50 V (unclipped:
    the lamps light, nothing clips), and the step sizes the error norm picks scale with it
    (atol is negligible beside rtol × volts).  So the two runs take the same steps and
    their watch crossings (ξ = 0) come at the same times, while the larger one logs every
    excursion past 50 V, each at a time where the output is 50 V."""
    opts = {"rtol": 1e-8, "atol": 1e-12, "sample_dt": 0.5}
    runs = []
    for xi0 in ("1 ft", "3 ft"):
        m = Machine("fig06_mass_spring", options=SolverOptions(**opts),
                    assignments={"xi0": xi0, "unclipped": "on"})
        runs.append((m, m.run_until(20.0)))
    (small, a), (large, b) = runs
    assert a.status == b.status == "ok"
    lamp = [e for e in b.events if e.kind in ("overload", "overload_end")]
    assert not [e for e in a.events if e.kind in ("overload", "overload_end")]
    assert len(lamp) >= 18 and {e.element for e in lamp} == {"A1", "A2", "A3"}
    for e in lamp:
        assert abs(e.signals[large.net.signal_index[e.element]]) == pytest.approx(50.0, rel=1e-9)
    assert large.sim.stats["steps"] == small.sim.stats["steps"]
    assert large.sim.stats["rejected"] == small.sim.stats["rejected"]
    zeros_a = [e.t for e in a.events if e.kind == "watch"]
    zeros_b = [e.t for e in b.events if e.kind == "watch"]
    assert len(zeros_a) == len(zeros_b) == 40
    assert np.max(np.abs(np.subtract(zeros_a, zeros_b))) < 1e-10
    assert np.max(np.abs(b.state - 3 * a.state)) < 1e-7 * np.max(np.abs(b.state))


def test_lamp_crossings_are_the_same_however_the_run_is_cut_into_chunks() -> None:
    """A lamp crossing located in a step that reaches past the chunk's end is logged by the
    next chunk, before anything else: events (times, snapshots) and states are those of
    one call, bit for bit, with chunk ends put just before and after every crossing."""
    T = 300.0
    set48 = {"fuel_energy": "48000 ft*lbf"}
    m1 = Machine("pescara", assignments=set48)
    one = m1.run_until(T)
    lit = [e.t for e in one.events if e.kind in ("overload", "overload_end")]
    assert len(lit) > 50
    cuts = sorted({*np.linspace(T / 200, T, 200).tolist(),
                   *(t + d for t in lit for d in (-1e-9, 1e-9))} - {T}) + [T]
    m = Machine("pescara", assignments=set48)
    parts = [m.run_until(t) for t in cuts]
    evs = [e for c in parts for e in c.events]
    assert [(e.t, e.kind, e.element) for e in evs] == [(e.t, e.kind, e.element)
                                                       for e in one.events]
    assert all(np.array_equal(a.signals, b.signals) for a, b in zip(evs, one.events,
                                                                    strict=True))
    assert np.array_equal(m.sim.state, m1.sim.state)
