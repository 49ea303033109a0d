"""Guards: each cone reads what the whole network gives, and crossings are located exactly.

Locating a crossing evaluates only the guard's cone (the ops its value depends
on).  The reference for a cone is the full evaluation of the same state: the
cone's signals start as NaN, so any input missing from a cone shows, and the
values must agree bit for bit, for every guard of every patch, in the modes
the machine really passes through.  The reference for a located time is the
guard itself on the step's interpolant: crossed at that time, not crossed a
few rounding units before.
"""

from __future__ import annotations

import glob
import os

import numpy as np
import pytest

from beac.engine import kernel as K
from beac.engine.machine import Machine

PATCHES = sorted(os.path.splitext(os.path.basename(f))[0]
                 for f in glob.glob(os.path.join(os.path.dirname(__file__), "..", "..",
                                                 "patches", "*.toml")))


def _guard_values(m: Machine, y: np.ndarray, j0: int, j1: int, q0: int, q1: int,
                  fill: float) -> np.ndarray:
    net, b = m.net, m.sim.b
    ns, no, ng = net.n_signals, net.ops.shape[0], net.guards.shape[0]
    v, raw, aux = np.full(ns, fill), np.full(ns, fill), np.full(no, fill)
    dy, dr = np.full(len(y), fill), np.full(len(y), fill)
    gv, ge = np.zeros(ng), np.zeros(ng, np.int64)
    K.evaluate(net.ops, net.args, net.seq, q0, q1, m.sim.p, y, b.modes.copy(), b.relay_state,
               v, raw, aux, dy, dr, False)
    K.guards(j0, j1, net.guards, net.ops, m.sim.p, y, v, raw, aux, dr, b.modes, b.relay_state,
             b.lamp_on, gv, ge)
    return gv[j0:j1], ge[j0:j1]


@pytest.mark.parametrize("patch", PATCHES)
def test_every_guard_cone_reads_what_the_full_network_gives(patch: str) -> None:
    m = Machine(patch)
    net = m.net
    ng = net.guards.shape[0]
    assert ng > 0
    rng = np.random.default_rng(7)
    until = float(m.patch.run.get("until", 50.0))
    checked = 0
    for t in np.linspace(until / 20, until / 2, 6):
        m.run_until(t)
        y0 = m.sim.state
        for _ in range(4):
            y = y0 * (1 + 1e-3 * rng.standard_normal(len(y0)))
            full, fexp = _guard_values(m, y, 0, ng, 0, K.FULL, 0.0)
            for j in range(ng):
                c0, c1 = int(net.guards[j, K.G_C0]), int(net.guards[j, K.G_C1])
                val, exp = _guard_values(m, y, j, j + 1, c0, c1, np.nan)
                assert exp[0] == fexp[j]
                if exp[0] != 0:
                    assert val[0] == full[j], (patch, j, net.guards[j])
                    checked += 1
    assert checked > 0


def test_cones_are_small_parts_of_the_network() -> None:
    """The point of the cones: in pescara a comparator reads a handful of the 31 ops."""
    net = Machine("pescara").net
    size = {name: int(net.guards[j, K.G_C1] - net.guards[j, K.G_C0])
            for j in range(net.guards.shape[0]) if net.guards[j, 0] == K.G_CMP
            for name, i in net.op_index.items() if i == net.guards[j, 1]}
    # Av reads ẋ = A17 = -A15: the state of A15 and A17 itself, and Av
    assert size["Av"] == 3
    # an integrator limit reads the integrator's state only
    lims = [int(net.guards[j, K.G_C1] - net.guards[j, K.G_C0])
            for j in range(net.guards.shape[0]) if net.guards[j, 0] == K.G_INT_HI]
    assert lims and max(lims) == 0
    full = net.ops.shape[0] + net.n_states
    assert max(size.values()) < full / 2


def _on_located_step(m: Machine, tq: float, j: int) -> tuple[float, int]:
    """Guard ``j`` at ``tq`` on the machine's present step, in the modes of that step."""
    net, b = m.net, m.sim.b
    ng = net.guards.shape[0]
    gv, ge = np.zeros(ng), np.zeros(ng, np.int64)
    val = K._guard_at(tq, j, net.guards, net.ops, net.args, net.seq, m.sim.p,
                      b.fs[K.F_SEG_T0], b.fs[K.F_SEG_H], b.seg_y0, b.seg_F, b.seg_modes,
                      b.seg_relays, b.lamp_on, np.zeros(net.n_states), np.zeros(net.n_signals),
                      np.zeros(net.n_signals), np.zeros(len(net.ops)), np.zeros(net.n_states),
                      np.zeros(net.n_states), gv, ge)
    return val, int(ge[j])


@pytest.mark.parametrize("rtol", [1e-5, 1e-10])
def test_each_switching_is_located_to_rounding_on_its_own_step(rtol: float) -> None:
    """A located crossing time is the first on the crossed side: the guard, evaluated on
    the step's own interpolant in the modes before the switching, has crossed at the time
    given and had not crossed a few rounding units of time earlier."""
    from beac.engine.compile import parse_assignments
    from beac.engine.machine import options_for
    m0 = Machine("pescara")
    net, patch = m0.net, m0.patch
    opts = options_for(patch, rtol=rtol, atol=rtol)

    def machine() -> Machine:
        return Machine(patch, parse_assignments({}, net), opts, network=net)

    times = sorted({e.t for e in machine().run_until(60.0).events if e.t > 30.0})[:20]
    assert len(times) == 20
    for te in times:
        m = machine()
        m.run_until(te - 1e-9)          # stops on the step that located te
        b = m.sim.b
        assert b.fs[K.F_SEG_END] == te and b.is_[K.I_NPEND] > 0
        pending = [int(j) for j in b.pend_g[:b.is_[K.I_NPEND]] if j >= 0]
        assert pending
        tol = 4e-16 * abs(te) + 1e-15
        for j in pending:
            at, e = _on_located_step(m, te, j)
            assert at * e < 0.0
            before, _ = _on_located_step(m, te - 3 * tol, j)
            assert before * e >= 0.0, (te, j)
