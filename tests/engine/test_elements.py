"""Atomic checks of each computing element against exact solutions."""

from __future__ import annotations

import numpy as np
import pytest

from beac.engine.compile import compile_patch
from beac.engine.errors import CompileError
from beac.engine.integrate import SolverOptions
from beac.engine.machine import Machine
from beac.engine.patch import PATCH_DIR, loads_patch

W = 2 * np.pi          # the artificial stroke: ξ̄ = 17 cos(2π t) V, S3 = −ξ̄
XI = 17.0


def machine(body: str, dt: float = 0.001) -> Machine:
    text = '[patch]\ntitle = "test"\n[include.stroke]\npatch = "fig11_artificial_stroke"\n' + body
    p = loads_patch(text, source="test.toml", base=PATCH_DIR)
    return Machine(p, options=SolverOptions(sample_dt=dt))


def test_limited_integrator_matches_the_exact_clamped_solution() -> None:
    """An integrator of a cosine with a diode limiter at ±H: it stops at the bound
    and resumes the instant its input reverses (Fig. 18's mechanism)."""
    m = machine('''
[elements.L1]
type = "integrator"
inputs = ["S3"]
limit = { lo = -2.0, hi = 2.0 }
[channels]
L = { signal = "L1" }
''')
    ch = m.run_until(5.0)
    t = ch.times
    L = ch.values[:, m.channels["L"].signal]
    a = XI / W              # free solution a sin ωt from rest
    H = 2.0
    t1 = np.arcsin(H / a) / W
    exact = np.empty_like(t)
    for i, tt in enumerate(t):
        c, ph = divmod(tt, 1.0)
        if tt < t1:
            exact[i] = a * np.sin(W * tt)
        elif tt < 0.25:
            exact[i] = H
        elif ph < 0.25:
            exact[i] = min(-H + a * (np.sin(W * ph) + 1.0), H) if c >= 1 else H
        elif ph < 0.75:
            exact[i] = max(H + a * (np.sin(W * ph) - 1.0), -H)
        else:
            exact[i] = min(-H + a * (np.sin(W * ph) + 1.0), H)
    assert np.max(np.abs(L - exact)) < 1e-8
    hits = [e for e in ch.events if e.element == "L1" and e.kind == "limit_hi"]
    assert hits[0].t == pytest.approx(t1, abs=1e-9)
    # after the first quarter the clamp at +H begins where −H + a(sin ωt + 1) = H
    t_hi = (np.arcsin(2 * H / a - 1.0)) / W + 1.0
    assert hits[1].t == pytest.approx(t_hi, abs=1e-9)
    rel = [e for e in ch.events if e.element == "L1" and e.kind == "limit_release"]
    assert [round(e.t, 9) for e in rel[:4]] == [0.25, 0.75, 1.25, 1.75]


def test_summer_limiter_clips_exactly() -> None:
    m = machine('''
[elements.C1]
type = "summer"
inputs = ["S3"]
limit = { lo = -5.0, hi = 8.0 }
[channels]
c = { signal = "C1" }
''')
    ch = m.run_until(2.0)
    out = ch.values[:, m.channels["c"].signal]
    exact = np.clip(XI * np.cos(W * ch.times), -5.0, 8.0)
    assert np.max(np.abs(out - exact)) < 1e-7
    hi = [e.t for e in ch.events if e.element == "C1" and e.kind == "limit_hi"]
    # engages (value 1) where 17 cos ωt falls to 8 ... alternately engage/release
    assert hi[0] == pytest.approx(np.arccos(8 / XI) / W, abs=1e-9)


def test_overload_lamp_lights_at_50V_and_the_output_clips_at_51V() -> None:
    """Appendix VI: linear to 50 V (the lamp lights), the glow tube holds 51 V."""
    m = machine('''
[elements.G1]
type = "summer"
inputs = [{ from = "S1", gain = 4 }]
[channels]
g = { signal = "G1" }
''')
    ch = m.run_until(1.0)
    g = ch.values[:, m.channels["g"].signal]
    amp = 4 * XI * W / 6.0                 # S1 = −ẋ̄ = (17·2π/6) sin ωt
    exact = -amp * np.sin(W * ch.times)
    assert np.max(g) == pytest.approx(51.0) and np.min(g) == pytest.approx(-51.0)
    inside = np.abs(exact) < 51
    assert np.max(np.abs(g[inside] - exact[inside])) < 1e-6
    assert np.all(g[~inside] == np.sign(exact[~inside]) * 51.0)
    lit = m.lamps["G1"]
    assert lit == pytest.approx(np.arcsin(50 / amp) / W, abs=1e-9)
    clip = [e.t for e in ch.events if e.element == "G1" and e.kind == "limit_lo"]
    assert clip[0] == pytest.approx(np.arcsin(51 / amp) / W, abs=1e-9)
    # latched until RESET
    m.run_until(1.2)
    assert m.lamps["G1"] == pytest.approx(lit)
    m.set_mode("RESET")
    assert m.lamps["G1"] is None and m.t == 0.0


def test_relay_pull_in_delay_shifts_the_contact_by_exactly_the_delay() -> None:
    body = '''
[elements.AR]
type = "highgain"
inputs = ["S2"]
[elements.RD]
type = "relay"
driver = "AR"
[elements.K]
type = "switch"
relay = "RD"
energized = "REFP"
released = "0"
[errors.RD]
delay = 0.01
'''
    m = machine(body)
    ideal = [e.t for e in m.run_until(3.0).events if e.kind == "relay"]
    m2 = machine(body)
    m2.assign({"RD.errors": "on"})
    delayed = [e.t for e in m2.run_until(3.0).events if e.kind == "relay"]
    assert len(ideal) == len(delayed) == 6
    assert np.allclose(np.array(delayed) - np.array(ideal), 0.01, atol=1e-12)


def test_boeing_and_donner_multipliers_and_the_divider() -> None:
    m = machine('''
[elements.MB]
type = "multiplier"
kind = "boeing"
x = "S2"
y = "S2"
[elements.MD]
type = "multiplier"
kind = "donner"
x = "S2"
y = "S6"
[elements.DV]
type = "divider"
kind = "donner"
inputs = [{ from = "S2", gain = 0.1 }]
divisor = "S5"
[channels]
mb = { signal = "MB" }
md = { signal = "MD" }
dv = { signal = "DV" }
''')
    ch = m.run_until(1.0)
    xi = XI * np.cos(W * ch.times)
    x = 21.0 + xi
    v = ch.values
    assert np.max(np.abs(v[:, m.channels["mb"].signal] - xi * xi / 50)) < 1e-7
    assert np.max(np.abs(v[:, m.channels["md"].signal] + xi * x / 100)) < 1e-7
    # Appendix II item 8: −100 (a1 R1/R2) e1/e2 with e2 = −x
    assert np.max(np.abs(v[:, m.channels["dv"].signal] - (-100 * 0.1 * xi / -x))) < 1e-7


def test_divider_halts_when_its_divisor_turns_positive() -> None:
    m = machine('''
[elements.DV]
type = "divider"
inputs = [{ from = "REFP", gain = 0.001 }]
divisor = "S3"
''')
    ch = m.run_until(3.0)
    assert ch.status == "halted"
    assert "divisor of DV" in ch.message
    # S3 = −17 cos ωt: already positive at 0.25 s... it starts negative and crosses at t = 0.25
    assert ch.t1 == pytest.approx(0.25, abs=1e-9)
    # the halting event carries the signals at its instant, as every event does: the
    # divisor there is zero, and S1, the integral of S3, at its extreme (a quarter period)
    halt = ch.events.signals[-1]
    assert halt[m.net.signal_index["S3"]] == pytest.approx(0.0, abs=1e-6)
    s1 = ch.values[:, m.net.signal_index["S1"]]
    assert abs(halt[m.net.signal_index["S1"]]) == pytest.approx(np.max(np.abs(s1)), rel=1e-5)
    assert np.max(np.abs(s1)) > 1.0


def test_function_generator_is_piecewise_linear_between_breakpoints() -> None:
    pts = [[-20.0, 10.0], [-5.0, 0.0], [0.0, -2.0], [10.0, 8.0], [20.0, 9.0]]
    m = machine(f'''
[elements.FG]
type = "funcgen"
from = "S2"
points = {pts}
[channels]
f = {{ signal = "FG" }}
''')
    ch = m.run_until(2.0)
    xi = XI * np.cos(W * ch.times)
    exact = np.interp(xi, [p[0] for p in pts], [p[1] for p in pts])
    assert np.max(np.abs(ch.values[:, m.channels["f"].signal] - exact)) < 1e-7


def test_an_algebraic_loop_is_refused_with_its_path() -> None:
    text = '''[patch]
title = "loop"
[elements.A1]
type = "summer"
inputs = ["A2"]
[elements.A2]
type = "summer"
inputs = ["A1"]
'''
    with pytest.raises(CompileError, match=r"algebraic loop A1 -> A2 -> A1"):
        compile_patch(loads_patch(text, source="loop.toml"))
