"""The digital reference: the free-piston machine written directly in physical
units, independent of any patch (the thesis's "digital method" counterpart).

State ``[x, v, P_E, P_C, P_b, Q]`` in ft, ft/s, lbf/ft², ft·lbf; the real
machine's seconds.  The physics is that of sections 4 to 12:

* Newton (eq. 3.1 with friction opposing the motion, eq. 12.1):
  ``M x'' = A_E P_E + A_C P_C − A_b P_b − C sgn(v) − ν v``;
* engine, standard diesel cycle (section 7.2): compression at ``n`` while
  ``v < 0``, constant pressure from the inner dead centre until
  ``∫ k/(k−1) A_E P_E v dt`` reaches the fuel energy (eq. 7.2.4), expansion
  at ``n'``; ``P_E = P_p`` while ``x > x_p`` (scavenging, section 13);
* compressor (eq. 9.3): polytropic at ``n_c`` between ``P_i`` and ``P_d``,
  held at a bound until the velocity reverses (eq. 9.2);
* gas spring (eq. 11.1): ``dP_b/dt = k P_b v/z``, held at ``P_o`` by the
  relief until the velocity reverses;
* ``y = x + c``, ``z = b − x`` (eqs. 4.2, 4.3).

Every switching is a terminal event of ``solve_ivp`` (with a direction set
by the present mode, so a restart never finds its own event again); the
integration restarts there.  This module doubles as the baseline of
``bench/engine.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from .freepiston import Reversal, cycle_metrics

G0 = 32.174  # lbm·ft/(lbf·s²)


@dataclass
class FreePistonData:
    A_E: float
    A_C: float
    A_b: float
    M: float        # slug
    x_p: float      # ft
    c: float
    b: float
    P_p: float      # lbf/ft²
    P_i: float
    P_d: float
    P_b0: float
    P_o: float
    C: float        # lbf
    nu: float       # lbf·s/ft
    n: float
    n_prime: float
    n_c: float
    k: float
    x_start: float  # ft
    fuel: float     # ft·lbf

    @classmethod
    def from_namespace(cls, ns: Any) -> FreePistonData:
        def q(name: str, unit: str) -> float:
            return float(ns[name].to(unit).magnitude)
        return cls(
            A_E=q("A_E", "ft**2"), A_C=q("A_C", "ft**2"), A_b=q("A_b", "ft**2"),
            M=q("M", "slug"), x_p=q("x_p", "ft"), c=q("c", "ft"), b=q("b", "ft"),
            P_p=q("P_p", "lbf/ft**2"), P_i=q("P_i", "lbf/ft**2"),
            P_d=q("P_d", "lbf/ft**2"), P_b0=q("P_b0", "lbf/ft**2"),
            P_o=q("P_o", "lbf/ft**2"), C=q("C", "lbf"), nu=q("v", "lbf*s/ft"),
            n=q("n", ""), n_prime=q("n_prime", ""), n_c=q("n_c", ""), k=q("k", ""),
            x_start=q("x_start", "ft"), fuel=q("fuel_energy", "ft*lbf"))


@dataclass
class ReferenceRun:
    reversals: list[Reversal]
    t_end: float
    status: str
    n_events: int
    samples: dict[str, np.ndarray] = field(default_factory=dict)

    def metrics(self, d: FreePistonData) -> dict[str, Any]:
        return cycle_metrics(self.reversals, c_in=d.c * 12, b_in=d.b * 12, x_p_in=d.x_p * 12,
                             halted=self.status != "ok", t_end_real=self.t_end)


def run_reference(d: FreePistonData, t_end: float, *, rtol: float = 1e-10,
                  sample_dt: float | None = None) -> ReferenceRun:
    """Integrate the machine from rest at ``x_start`` for ``t_end`` real seconds."""
    mode = {"out": False, "held": d.x_start > d.x_p, "burn": False, "comp": 0, "relief": False}

    def rhs(t: float, s: np.ndarray) -> np.ndarray:
        x, v, pe, pc, pb, _ = s
        y = x + d.c
        z = d.b - x
        fric = -d.C * (1.0 if mode["out"] else -1.0) - d.nu * v
        dv = (d.A_E * pe + d.A_C * pc - d.A_b * pb + fric) / d.M
        if mode["held"] or mode["burn"]:
            dpe = 0.0
        else:
            dpe = -(d.n_prime if mode["out"] else d.n) * pe * v / x
        dpc = 0.0 if mode["comp"] else -d.n_c * pc * v / y
        dpb = 0.0 if mode["relief"] else d.k * pb * v / z
        dq = d.k / (d.k - 1.0) * d.A_E * pe * v if mode["out"] else 0.0
        return np.array([v, dv, dpe, dpc, dpb, dq])

    def reversal(t: float, s: np.ndarray) -> float:
        return s[1]

    def port(t: float, s: np.ndarray) -> float:
        return s[0] - d.x_p

    def burn_end(t: float, s: np.ndarray) -> float:
        return s[5] - d.fuel if mode["burn"] else -1.0

    def comp_hi(t: float, s: np.ndarray) -> float:
        return s[3] - d.P_d if mode["comp"] == 0 else -1.0

    def comp_lo(t: float, s: np.ndarray) -> float:
        return s[3] - d.P_i if mode["comp"] == 0 else 1.0

    def relief(t: float, s: np.ndarray) -> float:
        return s[4] - d.P_o if not mode["relief"] else 1.0

    def head(t: float, s: np.ndarray) -> float:
        return min(s[0], d.b - s[0])

    events = [reversal, port, burn_end, comp_hi, comp_lo, relief, head]
    for ev in events:
        ev.terminal = True  # type: ignore[attr-defined]
    burn_end.direction = 1.0  # type: ignore[attr-defined]
    comp_hi.direction = 1.0  # type: ignore[attr-defined]
    comp_lo.direction = -1.0  # type: ignore[attr-defined]
    relief.direction = -1.0  # type: ignore[attr-defined]
    head.direction = -1.0  # type: ignore[attr-defined]

    s = np.array([d.x_start, 0.0, d.P_p, d.P_i, d.P_b0, 0.0])
    t = 0.0
    revs: list[Reversal] = []
    n_ev = 0
    status = "ok"
    samples_t: list[np.ndarray] = []
    samples_y: list[np.ndarray] = []
    while t < t_end:
        reversal.direction = -1.0 if mode["out"] else 1.0  # type: ignore[attr-defined]
        port.direction = -1.0 if mode["held"] else 1.0  # type: ignore[attr-defined]
        sol = solve_ivp(rhs, (t, t_end), s, method="DOP853", rtol=rtol, atol=1e-12,
                        events=events, dense_output=sample_dt is not None)
        if sample_dt is not None and sol.sol is not None:
            grid = np.arange(np.ceil(t / sample_dt) * sample_dt, sol.t[-1], sample_dt)
            samples_t.append(grid)
            samples_y.append(sol.sol(grid).T)
        if sol.status == -1:
            status = "failed"
            break
        if sol.status == 0:
            t = t_end
            break
        n_ev += 1
        t = float(sol.t[-1])
        s = sol.y[:, -1].copy()
        which = next(i for i, te in enumerate(sol.t_events) if len(te))
        ev = events[which]
        if ev is reversal:
            revs.append(Reversal(t, mode["out"], s[0] * 12.0, s[2] / 144.0))
            s[1] = 0.0
            mode["out"] = not mode["out"]
            mode["comp"] = 0            # the limiters release as the velocity reverses
            mode["relief"] = False
            if mode["out"]:             # inner dead centre: the burn starts
                mode["burn"] = True
                s[5] = 0.0
            else:
                mode["burn"] = False
        elif ev is port:
            mode["held"] = not mode["held"]
            if mode["held"]:
                s[2] = d.P_p
        elif ev is burn_end:
            mode["burn"] = False
        elif ev is comp_hi:
            mode["comp"] = 1
            s[3] = d.P_d
        elif ev is comp_lo:
            mode["comp"] = -1
            s[3] = d.P_i
        elif ev is relief:
            mode["relief"] = True
            s[4] = d.P_o
        elif ev is head:
            status = "head"
            break
    run = ReferenceRun(revs, t, status, n_ev)
    if samples_t:
        tt = np.concatenate(samples_t)
        yy = np.concatenate(samples_y)
        run.samples = {"t": tt, "x_in": yy[:, 0] * 12, "P_E_psia": yy[:, 2] / 144,
                       "P_C_psia": yy[:, 3] / 144, "P_b_psia": yy[:, 4] / 144}
    return run


def reference_for(machine: Any, t_end_real: float, **kw: Any) -> tuple[ReferenceRun,
                                                                       FreePistonData]:
    """The digital reference with the machine's present settings."""
    d = FreePistonData.from_namespace(machine.net.namespace(machine.settings))
    return run_reference(d, t_end_real, **kw), d
