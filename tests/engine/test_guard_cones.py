"""Each guard's cone gives the guard's value exactly as a whole-network evaluation does.

Locating a crossing evaluates only the guard's cone (the ops its value depends
on).  The reference here is the full evaluation of the same state: the cone's
signals start as NaN, so any input missing from a cone shows, and the values
must agree bit for bit, for every guard of every patch, in the modes the
machine really passes through.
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
