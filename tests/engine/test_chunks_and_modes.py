"""Chunk invariance, determinism, RESET/OPERATE/HOLD, settings between chunks."""

from __future__ import annotations

import numpy as np
import pytest

from beac.engine.machine import Machine
from beac.engine.units import Q_


def _events(m: Machine, ends: list[float]) -> tuple[np.ndarray, list[tuple[float, str, str]]]:
    evs = []
    for t in ends:
        ch = m.run_until(t)
        evs += [(e.t, e.kind, e.element) for e in ch.events]
    return m.sim.state, evs


@pytest.mark.parametrize("patch", ["fig09_isentropic", "fig23_friction", "fig14_nonpolytropic"])
def test_n_chunks_give_the_states_and_events_of_one_run(patch: str) -> None:
    T = 7.3
    one, ev1 = _events(Machine(patch), [T])
    many, evn = _events(Machine(patch), list(np.linspace(T / 100, T, 100)))
    odd = [0.013, 0.5, 0.51, 2.0, 2.0001, 4.7, T]
    ragged, evr = _events(Machine(patch), odd)
    scale = np.maximum(np.abs(one), 1.0)
    assert np.max(np.abs(many - one) / scale) < 1e-12
    assert np.max(np.abs(ragged - one) / scale) < 1e-12
    assert ev1 == evn == evr
    assert len(ev1) > 10


@pytest.mark.parametrize("patch", ["fig06_mass_spring", "fig25_relay_driver", "fig12_polytropic",
                                   "pescara"])
def test_n_chunks_give_the_samples_of_one_run_bit_for_bit(patch: str) -> None:
    """Chunk ends that fall inside a step (many short chunks, several inside one step)
    still take every sample from that step's own interpolant, as one call does."""
    T = 3.0
    one = Machine(patch).run_until(T)
    for ends in (list(np.linspace(T / 300, T, 300)), [0.0123, 0.0124, 0.0125, 0.7, 0.70001, T]):
        m = Machine(patch)
        parts = [m.run_until(t) for t in ends]
        t = np.concatenate([c.times for c in parts])
        vals = np.concatenate([c.values for c in parts])
        assert np.array_equal(t, one.times)
        assert np.array_equal(vals, one.values)


@pytest.mark.parametrize("lead", [0.0195, 0.019, 0.01, 0.0005])
def test_chunk_ends_just_before_a_switching_keep_every_sample(lead: float) -> None:
    """A chunk that ends between a step's start and the switching it located leaves the
    samples up to the switching for the next chunk: they must still come from the modes
    before it.  The relay driver flips exactly at the sine's zeros (Fig. 25, t = 0.25 + k/2),
    so every sample's sign must be the sine's, and equal the samples of one run."""
    zero = 22.25
    one = Machine("fig25_relay_driver").run_until(zero + 0.5)
    m = Machine("fig25_relay_driver")
    a, b = m.run_until(zero - lead), m.run_until(zero + 0.5)
    t = np.concatenate([a.times, b.times])
    vals = np.concatenate([a.values, b.values])
    assert np.array_equal(t, one.times) and np.array_equal(vals, one.values)
    ch = m.channels
    xi, drv = vals[:, ch["xi"].signal], vals[:, ch["driver"].signal]
    near = (t > zero - 0.03) & (t < zero + 0.03) & (np.abs(xi) > 1e-6)
    assert near.sum() > 50
    assert np.all(np.sign(drv[near]) == -np.sign(xi[near]))      # −ε when ξ > 0


def test_same_settings_same_output_bit_for_bit() -> None:
    a = Machine("fig12_polytropic").run_until(6.0)
    b = Machine("fig12_polytropic").run_until(6.0)
    assert np.array_equal(a.values, b.values) and np.array_equal(a.times, b.times)
    assert [e.t for e in a.events] == [e.t for e in b.events]


def test_samples_are_on_the_absolute_grid_whatever_the_chunks() -> None:
    m = Machine("fig06_mass_spring")
    ts = np.concatenate([m.run_until(t).times for t in (0.0123, 0.5, 0.77, 1.0)])
    assert np.allclose(ts, 0.005 * np.arange(len(ts)), atol=1e-12)
    assert ts[-1] == pytest.approx(1.0)


def test_reset_hold_operate() -> None:
    m = Machine("fig06_mass_spring", mode="RESET")
    ch = m.run_for(1.0)
    assert m.t == 0.0 and ch.times.size == 0
    assert m.sim.state[m.net.state_index["A2"]] == pytest.approx(-20.0)   # −ξ0/α_ξ
    m.set_mode("OPERATE")
    m.run_for(1.0)
    held = m.sim.state.copy()
    m.set_mode("HOLD")
    m.run_for(3.0)
    assert m.t == pytest.approx(1.0)
    assert np.array_equal(m.sim.state, held)
    m.set_mode("OPERATE")
    m.run_for(0.5)
    assert m.t == pytest.approx(1.5)
    m.set_mode("RESET")
    assert m.t == 0.0 and m.sim.state[m.net.state_index["A2"]] == pytest.approx(-20.0)


def test_a_pot_turned_between_chunks_applies_from_the_boundary() -> None:
    """Fig. 6 with the damping pot raised at t = 5 s: from then on the closed form
    with the new damping, started from the state at 5 s."""
    m = Machine("fig06_mass_spring")
    m.run_until(5.0)
    xi5 = m.physical(m.sim.signals(), "xi")
    xid5 = m.physical(m.sim.signals(), "xid")
    m.assign({"P1": 0.9})
    ch = m.run_until(10.0)
    w0 = np.sqrt(Q_(39.4784176, "lbf/ft/slug").to("1/s**2").magnitude)
    c = 0.9                         # v/m in 1/s (pot × gain 1, alpha_t = 1)
    zeta = c / (2 * w0)
    wd = w0 * np.sqrt(1 - zeta**2)
    tau = ch.times - 5.0
    exact = np.exp(-zeta * w0 * tau) * (xi5 * np.cos(wd * tau)
                                        + (xid5 + zeta * w0 * xi5) / wd * np.sin(wd * tau))
    assert np.max(np.abs(m.physical(ch.values, "xi") - exact)) < 1e-6
    assert m.pot_values()["P1"] == 0.9


def test_a_parameter_with_units_recomputes_the_pots() -> None:
    m = Machine("fig06_mass_spring")
    m.assign({"v": "0.8 lbf*s/ft"})
    assert m.pot_values()["P1"] == pytest.approx(0.8)
    m.assign({"v": "10.9 N*s/m"})          # any unit of the right dimension
    assert m.pot_values()["P1"] == pytest.approx(Q_(10.9, "N*s/m").to("lbf*s/ft").magnitude)
