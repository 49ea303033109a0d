"""The free-piston machine as one compiled solver written by hand for it: a yardstick of
what this machine can do, for ``bench/engine.py``.

It is :func:`beac.analysis.reference.run_reference`'s model (the physics of the thesis's
sections 4 to 12 in physical units: six states, five modes, seven switching conditions)
solved the way the engine solves a patch, but written out for this one model and
compiled with numba: Dormand–Prince 8(5,3) steps with the engine's step-size control,
each switching condition checked at every step's end and located on the step's
7th-order interpolant (regula falsi with the Illinois rule), the step cut there, the
modes switched and the integration going on at the same step size.  Nothing else: no
amplifiers, pots, limiters, relays, overload lamps or scale factors, no event log and
no samples (the reversals it records are what the frequency and stroke are read from).
It shares no code with the engine (its interpolant is the same formula, written again
here), so that it stands for a solver written apart from this project.

Both are compiled code, so the machine's changes of speed move both alike, where they
move the ``solve_ivp`` baseline (mostly Python) more than the engine: the ratio of the
engine to this solver is steadier than the ratio to the baseline.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.integrate._ivp import dop853_coefficients as _dop

from beac.analysis.freepiston import Reversal, cycle_metrics
from beac.analysis.reference import FreePistonData

_A, _B, _C = _dop.A, _dop.B, _dop.C
_E3, _E5, _D = _dop.E3, _dop.E5, _dop.D
_N_STAGES = int(_dop.N_STAGES)                 # 12
_N_EXT = int(_dop.N_STAGES_EXTENDED)           # 16

# the parameter vector
(Q_AE, Q_AC, Q_AB, Q_M, Q_XP, Q_C, Q_B, Q_PP, Q_PI, Q_PD, Q_PO, Q_FR, Q_NU, Q_N, Q_NP,
 Q_NC, Q_K, Q_FUEL) = range(18)
# the modes: moving out, engine port open (pressure held), burning, compressor valve
# (0 closed, 1 delivering, -1 taking in), gas-spring relief open
M_OUT, M_HELD, M_BURN, M_COMP, M_RELIEF = range(5)
# the switching conditions, each written to cross upwards through zero
G_REVERSAL, G_PORT, G_BURN_END, G_COMP_HI, G_COMP_LO, G_RELIEF, G_HEAD = range(7)
N_GUARDS = 7


def parameters(d: FreePistonData) -> np.ndarray:
    return np.array([d.A_E, d.A_C, d.A_b, d.M, d.x_p, d.c, d.b, d.P_p, d.P_i, d.P_d, d.P_o,
                     d.C, d.nu, d.n, d.n_prime, d.n_c, d.k, d.fuel])


@njit(cache=True)
def _rhs(s, md, q, out):
    x, v, pe, pc, pb = s[0], s[1], s[2], s[3], s[4]
    fric = -q[Q_FR] * (1.0 if md[M_OUT] else -1.0) - q[Q_NU] * v
    out[0] = v
    out[1] = (q[Q_AE] * pe + q[Q_AC] * pc - q[Q_AB] * pb + fric) / q[Q_M]
    if md[M_HELD] or md[M_BURN]:
        out[2] = 0.0
    else:
        out[2] = -(q[Q_NP] if md[M_OUT] else q[Q_N]) * pe * v / x
    out[3] = 0.0 if md[M_COMP] != 0 else -q[Q_NC] * pc * v / (x + q[Q_C])
    out[4] = 0.0 if md[M_RELIEF] else q[Q_K] * pb * v / (q[Q_B] - x)
    out[5] = q[Q_K] / (q[Q_K] - 1.0) * q[Q_AE] * pe * v if md[M_OUT] else 0.0


@njit(cache=True)
def _guard(k, s, md, q):
    """Condition ``k``'s value: it switches where this goes from below zero to zero or
    above (the directions ``run_reference`` gives its events)."""
    if k == G_REVERSAL:
        return -s[1] if md[M_OUT] else s[1]
    if k == G_PORT:
        return q[Q_XP] - s[0] if md[M_HELD] else s[0] - q[Q_XP]
    if k == G_BURN_END:
        return s[5] - q[Q_FUEL] if md[M_BURN] else -1.0
    if k == G_COMP_HI:
        return s[3] - q[Q_PD] if md[M_COMP] == 0 else -1.0
    if k == G_COMP_LO:
        return q[Q_PI] - s[3] if md[M_COMP] == 0 else -1.0
    if k == G_RELIEF:
        return q[Q_PO] - s[4] if not md[M_RELIEF] else -1.0
    return -min(s[0], q[Q_B] - s[0])


@njit(cache=True)
def _interp(x, y0, F, out):
    for i in range(y0.shape[0]):
        acc = F[6, i]
        acc = F[5, i] + acc * x
        acc = F[4, i] + acc * (1.0 - x)
        acc = F[3, i] + acc * x
        acc = F[2, i] + acc * (1.0 - x)
        acc = F[1, i] + acc * x
        acc = F[0, i] + acc * (1.0 - x)
        out[i] = y0[i] + acc * x


@njit(cache=True)
def _stages(s0, s1, y, h, K, md, q, yt):
    n = y.shape[0]
    for s in range(s0, s1):
        for i in range(n):
            acc = 0.0
            for j in range(s):
                acc += _A[s, j] * K[j, i]
            yt[i] = y[i] + h * acc
        _rhs(yt, md, q, K[s])


@njit(cache=True)
def _switch(k, s, md, q):
    """Condition ``k`` has switched at the state ``s``: the modes change and the states
    jump as ``run_reference`` makes them."""
    if k == G_REVERSAL:
        s[1] = 0.0
        md[M_OUT] = 1 - md[M_OUT]
        md[M_COMP] = 0
        md[M_RELIEF] = 0
        md[M_BURN] = md[M_OUT]
        if md[M_OUT]:
            s[5] = 0.0
    elif k == G_PORT:
        md[M_HELD] = 1 - md[M_HELD]
        if md[M_HELD]:
            s[2] = q[Q_PP]
    elif k == G_BURN_END:
        md[M_BURN] = 0
    elif k == G_COMP_HI:
        md[M_COMP] = 1
        s[3] = q[Q_PD]
    elif k == G_COMP_LO:
        md[M_COMP] = -1
        s[3] = q[Q_PI]
    elif k == G_RELIEF:
        md[M_RELIEF] = 1
        s[4] = q[Q_PO]


@njit(cache=True)
def run(y0, held, q, t_end, rtol, atol, revs):
    """Integrate from ``y0`` at rest to ``t_end`` (real seconds).  The reversals go into
    the rows of ``revs`` (time, outer dead centre, x, engine pressure).  Returns
    ``(reversals, steps, rejected, evaluations, switchings, halted)``."""
    n = y0.shape[0]
    y = y0.copy()
    md = np.zeros(5, np.int64)
    md[M_HELD] = held
    K = np.zeros((_N_EXT, n))
    f = np.zeros(n)
    yt = np.zeros(n)
    ynew = np.zeros(n)
    F = np.zeros((7, n))
    g0 = np.zeros(N_GUARDS)
    g1 = np.zeros(N_GUARDS)
    _rhs(y, md, q, f)
    for k in range(N_GUARDS):
        g0[k] = _guard(k, y, md, q)
    # the initial step (Hairer, Nørsett & Wanner, II.4), as solve_ivp chooses it
    sc = 0.0
    d0 = 0.0
    d1 = 0.0
    for i in range(n):
        sc = atol + abs(y[i]) * rtol
        d0 += (y[i] / sc) ** 2
        d1 += (f[i] / sc) ** 2
    d0, d1 = np.sqrt(d0 / n), np.sqrt(d1 / n)
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    for i in range(n):
        yt[i] = y[i] + h0 * f[i]
    _rhs(yt, md, q, K[1])
    d2 = 0.0
    for i in range(n):
        d2 += ((K[1, i] - f[i]) / (atol + abs(y[i]) * rtol)) ** 2
    d2 = np.sqrt(d2 / n) / h0
    h1 = max(1e-6, h0 * 1e-3) if max(d1, d2) <= 1e-15 else (0.01 / max(d1, d2)) ** (1 / 8)
    h = min(100 * h0, h1)
    t = 0.0
    n_rhs, n_steps, n_rej, n_sw, n_rev = 2, 0, 0, 0, 0
    while t < t_end:
        h = min(h, t_end - t)
        rejected = False
        while True:
            for i in range(n):
                K[0, i] = f[i]
            _stages(1, _N_STAGES, y, h, K, md, q, yt)
            for i in range(n):
                acc = 0.0
                for j in range(_N_STAGES):
                    acc += _B[j] * K[j, i]
                ynew[i] = y[i] + h * acc
            _rhs(ynew, md, q, K[_N_STAGES])
            n_rhs += _N_STAGES
            e5 = 0.0
            e3 = 0.0
            for i in range(n):
                sc = atol + max(abs(y[i]), abs(ynew[i])) * rtol
                a5 = 0.0
                a3 = 0.0
                for j in range(_N_STAGES + 1):
                    a5 += _E5[j] * K[j, i]
                    a3 += _E3[j] * K[j, i]
                e5 += (a5 / sc) ** 2
                e3 += (a3 / sc) ** 2
            err = 0.0 if e5 == 0.0 else abs(h) * e5 / np.sqrt((e5 + 0.01 * e3) * n)
            if err < 1.0:
                break
            h *= max(0.2, 0.9 * err ** (-1 / 8))
            rejected = True
            n_rej += 1
        n_steps += 1
        factor = 10.0 if err == 0.0 else min(10.0, 0.9 * err ** (-1 / 8))
        if rejected:
            factor = min(1.0, factor)
        first = -1
        for k in range(N_GUARDS):
            g1[k] = _guard(k, ynew, md, q)
            if g0[k] < 0.0 <= g1[k]:
                first = k
        if first < 0:
            t += h
            for i in range(n):
                y[i] = ynew[i]
                f[i] = K[_N_STAGES, i]
            for k in range(N_GUARDS):
                g0[k] = g1[k]
            h *= factor
            continue
        # a switching inside the step: its interpolant, and the earliest crossing on it
        _stages(_N_STAGES + 1, _N_EXT, y, h, K, md, q, yt)
        n_rhs += _N_EXT - _N_STAGES - 1
        for i in range(n):
            dy = ynew[i] - y[i]
            F[0, i] = dy
            F[1, i] = h * f[i] - dy
            F[2, i] = 2.0 * dy - h * (K[_N_STAGES, i] + f[i])
            for r in range(4):
                acc = 0.0
                for j in range(_N_EXT):
                    acc += _D[r, j] * K[j, i]
                F[3 + r, i] = h * acc
        x_first = 2.0
        tol = (4e-16 * (t + h) + 1e-15) / h
        for k in range(N_GUARDS):
            if not g0[k] < 0.0 <= g1[k]:
                continue
            xa, xb, fa, fb = 0.0, 1.0, g0[k], g1[k]
            side = 0
            for _ in range(100):
                if xb - xa <= tol:
                    break
                xc = xb - fb * (xb - xa) / (fb - fa)
                if not xa < xc < xb:
                    xc = 0.5 * (xa + xb)
                _interp(xc, y, F, yt)
                fc = _guard(k, yt, md, q)
                if fc >= 0.0:
                    xb, fb = xc, fc
                    if side == 1:
                        fa *= 0.5
                    side = 1
                else:
                    xa, fa = xc, fc
                    if side == -1:
                        fb *= 0.5
                    side = -1
            if xb < x_first:
                x_first = xb
                first = k
        _interp(x_first, y, F, yt)
        for i in range(n):
            y[i] = yt[i]
        t += x_first * h
        n_sw += 1
        if first == G_HEAD:
            return n_rev, n_steps, n_rej, n_rhs, n_sw, True
        if first == G_REVERSAL and n_rev < revs.shape[0]:
            revs[n_rev, 0] = t
            revs[n_rev, 1] = md[M_OUT]
            revs[n_rev, 2] = y[0] * 12.0
            revs[n_rev, 3] = y[2] / 144.0
            n_rev += 1
        _switch(first, y, md, q)
        _rhs(y, md, q, f)
        n_rhs += 1
        for k in range(N_GUARDS):
            g0[k] = _guard(k, y, md, q)
    return n_rev, n_steps, n_rej, n_rhs, n_sw, False


def solve(d: FreePistonData, t_end: float, rtol: float, atol: float = 1e-12
          ) -> tuple[dict, dict]:
    """The machine from rest for ``t_end`` real seconds: its metrics (as the reference's)
    and the solver's counts."""
    revs = np.zeros((int(t_end * 40) + 16, 4))
    y0 = np.array([d.x_start, 0.0, d.P_p, d.P_i, d.P_b0, 0.0])
    n_rev, steps, rej, n_rhs, n_sw, halted = run(y0, int(d.x_start > d.x_p), parameters(d),
                                                 t_end, rtol, atol, revs)
    rv = [Reversal(float(r[0]), bool(r[1]), float(r[2]), float(r[3])) for r in revs[:n_rev]]
    metrics = cycle_metrics(rv, c_in=d.c * 12, b_in=d.b * 12, x_p_in=d.x_p * 12,
                            halted=halted, t_end_real=t_end)
    return metrics, {"steps": steps, "rejected": rej, "rhs_evaluations": n_rhs,
                     "switchings": n_sw}
