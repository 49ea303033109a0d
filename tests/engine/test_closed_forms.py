"""Patches against closed-form solutions (numbers from outside the engine)."""

from __future__ import annotations

import numpy as np
import pytest

from beac.analysis.runs import run_patch
from beac.engine.units import Q_


def test_fig06_mass_spring_damper_matches_closed_form() -> None:
    """Fig. 6, m ξ'' + v ξ' + K ξ = 0: 20 periods within 1e-6 of the amplitude."""
    res = run_patch("fig06_mass_spring", until=20.0)
    m = Q_(1, "slug").to("kg").magnitude
    K = Q_(39.4784176, "lbf/ft").to("N/m").magnitude
    v = Q_(0.4, "lbf*s/ft").to("N*s/m").magnitude
    w0 = np.sqrt(K / m)
    zeta = v / (2 * np.sqrt(K * m))
    wd = w0 * np.sqrt(1 - zeta**2)
    t = res.times
    exact = np.exp(-zeta * w0 * t) * (np.cos(wd * t) + zeta * w0 / wd * np.sin(wd * t))  # ft
    exact_v = -np.exp(-zeta * w0 * t) * (w0**2 / wd) * np.sin(wd * t)                    # ft/s
    assert t[-1] == pytest.approx(20.0)
    assert res.chunk.status == "ok"
    assert np.max(np.abs(res.channel("xi") - exact)) < 1e-6 * 1.0
    assert np.max(np.abs(res.channel("xid") - exact_v)) < 1e-6 * w0
    # the frequency metric sees the damped frequency
    f = res.metrics()["frequency"]["computer_hz"]
    assert f == pytest.approx(wd / (2 * np.pi), rel=1e-6)


def test_artificial_stroke_is_the_displaced_sinusoid(stroke_omega: float) -> None:
    """Fig. 11: x = x0 + A cos ωt, y = x + c, z = b − x (eqs. 4.2, 4.3)."""
    res = run_patch("fig11_artificial_stroke", until=5.0)
    t = res.times
    x = 10.5 + 8.5 * np.cos(stroke_omega * t)
    assert np.max(np.abs(res.channel("x") - x)) < 1e-7
    assert np.max(np.abs(res.channel("y") - (x + 1.24))) < 1e-7
    assert np.max(np.abs(res.channel("z") - (21.14 - x))) < 1e-7
    xd_ft_s = -8.5 / 12 * stroke_omega * np.sin(stroke_omega * t)
    assert np.max(np.abs(res.channel("xd") - xd_ft_s)) < 1e-7


def test_relay_driver_switches_at_the_exact_zero_crossings(stroke_omega: float) -> None:
    """Figs. 25/26: the relay flips where ξ = A cos ωt crosses zero, to 1e-9 s."""
    res = run_patch("fig25_relay_driver", until=5.0)
    flips = [e for e in res.chunk.events if e.kind == "relay" and e.element == "RD"]
    times = np.array([e.t for e in flips])
    exact = (0.5 + np.arange(len(times))) * np.pi / stroke_omega   # 0.25, 0.75, ... s
    assert len(times) == 10
    assert np.max(np.abs(times - exact)) < 1e-9
    # first release (ξ goes negative at t = 0.25), then pull-in, alternately
    assert [e.value for e in flips] == [0, 1] * 5
    # the driver's output is the square wave ±ε = ±10 V
    drv = res.channel("driver")
    xi = res.channel("xi")
    away = np.abs(xi) > 1e-6
    assert np.all(drv[away] == np.where(xi[away] > 0, -10.0, 10.0))
    contact = res.channel("contact")
    assert np.all(contact[away] == np.where(xi[away] > 0, 50.0, 0.0))


def test_friction_follows_eq_12_1_and_switches_at_velocity_reversals(stroke_omega: float) -> None:
    """Figs. 23/24: F = −C − vẋ (ẋ > 0), C − vẋ (ẋ < 0), eq. 12.1."""
    res = run_patch("fig23_friction", until=5.0)
    t = res.times
    xd = -8.5 / 12 * stroke_omega * np.sin(stroke_omega * t)     # ft/s
    F = np.where(xd > 0, -50.0 - 5.0 * xd, 50.0 - 5.0 * xd)
    away = np.abs(xd) > 1e-6
    assert np.max(np.abs(res.channel("F_F")[away] - F[away])) < 1e-6
    sw = np.array([e.t for e in res.chunk.events if e.element == "A13"
                   and e.kind == "comparator"])
    assert np.max(np.abs(sw - 0.5 * np.arange(1, len(sw) + 1))) < 1e-9
    assert len(sw) == 9   # reversals at 0.5, 1.0, ..., 4.5 s (t = 0 starts at rest)


def test_fig06_decays_to_nothing_and_runs_on() -> None:
    """Fig. 6 run for half an hour of computer time: ξ decays as exp(−ζω₀t) until its
    volts are some 1e-250, a thousand times below the smallest normal double's square
    root, and the run goes on (the step's error norm squares them to zero), at the
    closed form's envelope."""
    res = run_patch("fig06_mass_spring", until=2815.0, sample_dt=5.0, rtol=1e-9)
    m = Q_(1, "slug").to("kg").magnitude
    K = Q_(39.4784176, "lbf/ft").to("N/m").magnitude
    v = Q_(0.4, "lbf*s/ft").to("N*s/m").magnitude
    w0 = np.sqrt(K / m)
    zeta = v / (2 * np.sqrt(K * m))
    assert res.chunk.status == "ok", res.chunk.message
    t = res.times
    assert len(t) == 564 and t[-1] == pytest.approx(2815.0)
    xi = res.channel("xi")
    envelope = np.exp(-zeta * w0 * t) / np.sqrt(1 - zeta**2)           # ft
    assert np.all(np.abs(xi) <= envelope * (1 + 1e-6) + 1e-9)
    assert np.abs(xi[-1]) < 1e-200
    # once ξ is below atol its phase is not held to rtol, but it still crosses zero
    # about every half period (π/ω_d = 0.50025 s) to the end
    crossings = [e.t for e in res.chunk.events if e.element == "xi_zero"]
    wd = w0 * np.sqrt(1 - zeta**2)
    assert crossings[-1] > 2815.0 - np.pi / wd
    assert np.max(np.diff(crossings)) < 1.001 * np.pi / wd
