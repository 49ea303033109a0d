"""The compiled core: network evaluation, DOP853 steps, event location.

Everything here is numba-compiled and works on flat arrays that
:mod:`beac.engine.compile` builds from a patch, so one compiled kernel runs
every patch (an interpreter over an operation table, not generated code):
no per-patch compile time, and the same code runs one point or a batch.

Design, following PathSim's three event phases and SciPy's ``OdeSolver``:

* **step**: Dormand–Prince 8(5,3) with its 7th-order dense output
  (Hairer, Nørsett & Wanner; the Butcher tableau is taken from SciPy at import
  time, the stepping is written here so it can live inside the compiled loop).
  Modes (relay positions, limiter engagements, overload clips, multiplier
  quadrants, function-generator segments) are frozen during a step, so the
  right-hand side is smooth inside every step.
* **detect**: after each accepted step every guard is evaluated; a guard whose
  value has left the side its mode expects has crossed.
* **locate**: the crossing time is found on the dense interpolant by regula
  falsi with the Anderson–Björck modification and Dekker's rule, to a few
  rounding units of computer time, starting from the guards' values at the
  step's start (kept from the scan that ended the step before); each probe
  evaluates only the guard's cone (the ops its value reads), and the step is
  truncated there.  An overload lamp's crossing changes no derivative: it is
  located and logged inside the step, which goes on as taken (``_fire_passive``).
* **resolve**: the guard's element changes mode (state jumps: a limiter holds
  its bound exactly, an IC relay puts its integrator at its IC); every guard is
  then re-checked at that instant so cascades settle before the next step.  The
  step goes on with the size it had, not grown across the switching.

``advance`` runs these as named phases (``_resolve``, ``_try_step``, ``_detect``,
``_keep_segment``, ``_locate``, ``_sample``, ``_advance_point``), each taking the arrays
in a few bundles (the network, the tableau, the solver state, the outputs, the
scratch) instead of three dozen arguments.  The phases and everything they call
allocate nothing and are compiled without numba's reference counting (``_nrt=False``):
with it, every call passing a dozen arrays made two atomic operations per array, and
that was a third of the kernel's time.

Chunking never changes the step sequence: ``t_end`` only decides where the
kernel stops and where samples are interpolated, so N chunks give the same
states as one run (bit for bit) unless a setting changes in between.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.integrate._ivp import dop853_coefficients as _dop

# --- operation kinds -------------------------------------------------------
OP_REF = 1
OP_POT = 2
OP_SUM = 3
OP_INT = 4
OP_HG = 5
OP_MUL = 6
OP_DIV = 7
OP_SW = 8
OP_FG = 9

# parameter slots: op ``i`` reads its parameters at ``p[ops[i, C_PAR] + SLOT]``.  The
# compiler fills them by these names (each element type's lowering in
# :mod:`beac.engine.elements` says what goes in each slot), so the two cannot disagree.
REF_VOLTS = 0      # reference: its voltage
POT_SETTING = 0    # pot: its setting a, 0 <= a <= 1
SUM_OFFSET = 0     # summer: amplifier offset, then the limiter's (or glow tube's) bounds
SUM_LO = 1
SUM_HI = 2
INT_IC = 0         # integrator: initial condition, drift, limiter bounds
INT_DRIFT = 1
INT_LO = 2
INT_HI = 3
HG_LINEAR = 0      # high-gain amplifier: linear part, diode voltages a and b, offset, clip
HG_A = 1
HG_B = 2
HG_OFFSET = 3
HG_LO = 4
HG_HI = 5
MUL_COEF = 0       # multiplier: +1/50 or -1/100, offset, four quadrant gain errors, clip
MUL_OFFSET = 1
MUL_GAIN = 2       # MUL_GAIN + quadrant (bit 0 set when x < 0, bit 1 when y < 0)
MUL_LO = 6
MUL_HI = 7
DIV_SCALE = 0      # divider: scale, offset, clip
DIV_OFFSET = 1
DIV_LO = 2
DIV_HI = 3
FG_LO = 0          # function generator: clip, then the breakpoints' x, then their y
FG_HI = 1
FG_POINTS = 2

# op table columns
C_KIND = 0
C_OUT = 1
C_A0 = 2
C_A1 = 3
C_MODE = 4
C_LAMP = 5
C_PAR = 6
C_STATE = 7
C_X1 = 8
C_X2 = 9
C_X3 = 10
N_COLS = 11

# --- guard kinds -----------------------------------------------------------
G_AMP_HI = 1
G_AMP_LO = 2
G_LAMP_HI = 3
G_LAMP_LO = 4
G_INT_HI = 5
G_INT_LO = 6
G_INT_REL = 7
G_CMP = 8
G_QX = 9
G_QY = 10
G_FG_LO = 11
G_FG_HI = 12
G_DIV = 13
G_WATCH = 14
G_RELAY = 15  # not a guard: the event code of a delayed relay switching
G_LAMP_END = 16  # not a guard: the event code of an output coming back inside +-50 V

# overload lamp states (``lamp_on``): dark; lit and the output above +50 V; lit and
# below -50 V; lit and back inside the linear range.  A lit lamp stays lit until RESET,
# but every excursion past 50 V is an event, so each cycle's overloads are seen.
LAMP_DARK = 0
LAMP_ABOVE = 1
LAMP_BELOW = -1
LAMP_INSIDE = 2

# guard table columns: kind, op, two kind-specific fields, and the guard's cone
# (``seq[G_C0:G_C1]``: the entries of the evaluation sequence its value reads)
G_C0 = 4
G_C1 = 5
N_GCOLS = 6

# --- status codes ------------------------------------------------------------
ST_DONE = 0
ST_EVENTS_FULL = 1
ST_HALT_DIVISOR = 2
ST_HALT_STEP = 3
ST_HALT_NONFINITE = 4
ST_HALT_CHATTER = 5
ST_SAMPLES_FULL = 6
ST_GO = -1        # inside a call: the phase is done, go on
ST_RELAY_NOW = -2  # inside a call: a delayed relay switches at the present time

# float state vector (``fs``) slots
F_T = 0        # time of the integrator's current point
F_H = 1        # next step size
F_SEG_T0 = 2   # dense segment start
F_SEG_H = 3    # full step length the interpolant was built on
F_SEG_END = 4  # end of the valid part of the segment
F_PEND_T = 5   # time of the located, not yet resolved, event
F_LAST_EV = 6  # time of the last resolved event (chatter detection)
N_FS = 8

# int state vector (``is_``) slots
I_NPEND = 0    # number of pending guards
I_NEXT_K = 1   # index of the next sample time k*dt
I_SEG_OK = 2   # a dense segment exists
I_NSTEP = 3
I_NREJ = 4
I_NRHS = 5
I_CHATTER = 6
I_HALT_EL = 7  # op index that halted the run
I_NOUT = 8     # samples written by the present call
I_NEV = 9      # events logged by the present call
I_NPASS = 10   # passive crossings located in the dense segment and not yet logged
N_IS = 11

LINEAR = 50.0
SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
MAX_CASCADE = 64
CHATTER_LIMIT = 200

DOP_A = np.ascontiguousarray(_dop.A, dtype=np.float64)
DOP_B = np.ascontiguousarray(_dop.B, dtype=np.float64)
DOP_C = np.ascontiguousarray(_dop.C, dtype=np.float64)
DOP_E3 = np.ascontiguousarray(_dop.E3, dtype=np.float64)
DOP_E5 = np.ascontiguousarray(_dop.E5, dtype=np.float64)
DOP_D = np.ascontiguousarray(_dop.D, dtype=np.float64)
DOP_TAB = (DOP_A, DOP_B, DOP_C, DOP_E3, DOP_E5, DOP_D)
"""The Runge–Kutta tables as ``advance`` takes them (its ``tab`` bundle)."""
N_STAGES = int(_dop.N_STAGES)          # 12
N_STAGES_EXT = int(_dop.N_STAGES_EXTENDED)  # 16


FULL = -1  # ``q1`` of evaluate: the whole network's sequence


@njit(cache=True, _nrt=False)
def evaluate(ops, args, seq, q0, q1, p, y, modes, relay_state, v, raw, aux, dy, draw, init):
    """Fill signal values ``v`` (and raw pre-clip values) from states ``y``.

    Runs the entries ``seq[q0:q1]`` of the network's evaluation sequence: an
    entry ``-(i+1)`` copies integrator ``i``'s state to its output, an entry
    ``i`` evaluates op ``i`` (an integrator's derivative when op ``i`` is one).
    The compiler puts the whole network first (``q0 = 0, q1 = FULL``: states,
    the algebraic ops in dependency order, derivatives), then each guard's cone,
    the part of that sequence the guard's value depends on: locating a
    crossing evaluates only the cone, and the values the guard reads are the
    same, bit for bit, as after a full evaluation.

    With ``init`` true the clip/limit, comparator, quadrant and segment modes
    are (re)chosen from the values instead of being obeyed: used only when a
    machine starts or a setting changes, never inside a step.
    """
    if q1 == FULL:
        q1 = ops.shape[0] + y.shape[0]
    v[0] = 0.0
    raw[0] = 0.0
    for q in range(q0, q1):
        i = seq[q]
        if i < 0:
            i = -i - 1
            o = ops[i, C_OUT]
            st = ops[i, C_STATE]
            v[o] = y[st]
            raw[o] = y[st]
            continue
        k = ops[i, C_KIND]
        pb = ops[i, C_PAR]
        if k == OP_INT:
            st = ops[i, C_STATE]
            acc = 0.0
            for a in range(ops[i, C_A0], ops[i, C_A1]):
                acc += p[args[a, 1]] * v[args[a, 0]]
            d = -acc + p[pb + INT_DRIFT]
            draw[st] = d
            m = ops[i, C_MODE]
            rr = ops[i, C_X1]
            held = rr >= 0 and relay_state[rr] == ops[i, C_X2]
            if init and not held:
                ys = y[st]
                if ys >= p[pb + INT_HI] and d > 0.0:
                    modes[m] = 1
                elif ys <= p[pb + INT_LO] and d < 0.0:
                    modes[m] = -1
                else:
                    modes[m] = 0
            if held or modes[m] != 0:
                dy[st] = 0.0
            else:
                dy[st] = d
            continue
        o = ops[i, C_OUT]
        if k == OP_REF:
            v[o] = p[pb + REF_VOLTS]
            raw[o] = v[o]
            continue
        if k == OP_POT:
            v[o] = p[pb + POT_SETTING] * v[ops[i, C_X1]]
            raw[o] = v[o]
            continue
        if k == OP_SW:
            if relay_state[ops[i, C_X1]] == 1:
                v[o] = v[ops[i, C_X2]]
            else:
                v[o] = v[ops[i, C_X3]]
            raw[o] = v[o]
            continue
        lo = 0.0
        hi = 0.0
        r = 0.0
        if k == OP_SUM:
            acc = 0.0
            for a in range(ops[i, C_A0], ops[i, C_A1]):
                acc += p[args[a, 1]] * v[args[a, 0]]
            r = -acc + p[pb + SUM_OFFSET]
            lo = p[pb + SUM_LO]
            hi = p[pb + SUM_HI]
        elif k == OP_HG:
            acc = 0.0
            for a in range(ops[i, C_A0], ops[i, C_A1]):
                acc += p[args[a, 1]] * v[args[a, 0]]
            aux[i] = acc
            slot = ops[i, C_X1]
            if init:
                if acc > 0.0:
                    modes[slot] = 1
                elif acc < 0.0:
                    modes[slot] = -1
            if modes[slot] > 0:
                r = -p[pb + HG_LINEAR] * acc - p[pb + HG_A] + p[pb + HG_OFFSET]
            else:
                r = -p[pb + HG_LINEAR] * acc + p[pb + HG_B] + p[pb + HG_OFFSET]
            lo = p[pb + HG_LO]
            hi = p[pb + HG_HI]
        elif k == OP_MUL:
            xv = v[ops[i, C_X1]]
            yv = v[ops[i, C_X2]]
            qs = ops[i, C_X3]
            g = 1.0
            if qs >= 0:
                if init:
                    qd = 0
                    if xv < 0.0:
                        qd += 1
                    if yv < 0.0:
                        qd += 2
                    modes[qs] = qd
                g = 1.0 + p[pb + MUL_GAIN + modes[qs]]
            r = p[pb + MUL_COEF] * xv * yv * g + p[pb + MUL_OFFSET]
            lo = p[pb + MUL_LO]
            hi = p[pb + MUL_HI]
        elif k == OP_DIV:
            acc = 0.0
            for a in range(ops[i, C_A0], ops[i, C_A1]):
                acc += p[args[a, 1]] * v[args[a, 0]]
            den = v[ops[i, C_X1]]
            aux[i] = den
            if den != 0.0:
                r = -p[pb + DIV_SCALE] * acc / den + p[pb + DIV_OFFSET]
            else:
                r = p[pb + DIV_HI] if acc >= 0.0 else p[pb + DIV_LO]
            lo = p[pb + DIV_LO]
            hi = p[pb + DIV_HI]
        elif k == OP_FG:
            xin = v[ops[i, C_X1]]
            npt = ops[i, C_X2]
            slot = ops[i, C_X3]
            xs0 = pb + FG_POINTS
            ys0 = pb + FG_POINTS + npt
            if init:
                seg = 0
                while seg < npt - 2 and xin > p[xs0 + seg + 1]:
                    seg += 1
                modes[slot] = seg
            seg = modes[slot]
            x0 = p[xs0 + seg]
            x1 = p[xs0 + seg + 1]
            y0 = p[ys0 + seg]
            y1 = p[ys0 + seg + 1]
            r = y0 + (y1 - y0) * (xin - x0) / (x1 - x0)
            lo = p[pb + FG_LO]
            hi = p[pb + FG_HI]
        raw[o] = r
        m = ops[i, C_MODE]
        if init:
            if r > hi:
                modes[m] = 1
            elif r < lo:
                modes[m] = -1
            else:
                modes[m] = 0
        mm = modes[m]
        if mm == 1:
            v[o] = hi
        elif mm == -1:
            v[o] = lo
        else:
            v[o] = r


evaluate_init = evaluate
"""The evaluation that (re)chooses modes (``init`` true): the interpreter's, in a generated
kernel too (see :mod:`beac.engine.codegen`), where ``evaluate`` only follows the modes."""


@njit(cache=True, _nrt=False)
def guards(j0, j1, gd, ops, p, y, v, raw, aux, draw, modes, relay_state, lamp_on, gval, gexp):
    """Values and expected signs of guards ``j0 .. j1-1`` (sign 0: inactive).  An inactive
    guard's value is 0, except an overload lamp's guard, which keeps its value.

    A guard has crossed when ``gval * gexp < 0``.  The bodies are written out
    here rather than called per guard: a numba call that passes a dozen
    arrays costs more than the guard itself.
    """
    for j in range(j0, j1):
        kind = gd[j, 0]
        i = gd[j, 1]
        val = 0.0
        e = 0
        if kind == G_AMP_HI or kind == G_AMP_LO:
            m = modes[ops[i, C_MODE]]
            val = raw[ops[i, C_OUT]] - p[ops[i, C_PAR] + gd[j, 2]]
            if kind == G_AMP_HI:
                e = 1 if m == 1 else -1
            else:
                e = -1 if m == -1 else 1
        elif kind == G_LAMP_HI or kind == G_LAMP_LO:
            # the value even while inactive (sign 0): a lamp that goes out inside a step
            # (a passive crossing keeps the step) makes its other guard active, and that
            # guard's crossing is then located from the value the step began with
            ls = lamp_on[ops[i, C_LAMP]]
            if kind == G_LAMP_HI:
                val = raw[ops[i, C_OUT]] - LINEAR
                if ls != LAMP_BELOW:
                    e = 1 if ls == LAMP_ABOVE else -1
            else:
                val = raw[ops[i, C_OUT]] + LINEAR
                if ls != LAMP_ABOVE:
                    e = -1 if ls == LAMP_BELOW else 1
        elif kind == G_INT_HI or kind == G_INT_LO or kind == G_INT_REL:
            rr = ops[i, C_X1]
            held = rr >= 0 and relay_state[rr] == ops[i, C_X2]
            if not held:
                m = modes[ops[i, C_MODE]]
                st = ops[i, C_STATE]
                pb = ops[i, C_PAR]
                if kind == G_INT_REL:
                    if m != 0:
                        e = 1
                        val = draw[st] * m
                elif m == 0:
                    if kind == G_INT_HI:
                        e = -1
                        val = y[st] - p[pb + INT_HI]
                    else:
                        e = 1
                        val = y[st] - p[pb + INT_LO]
        elif kind == G_CMP:
            e = modes[ops[i, C_X1]]
            val = aux[i]
        elif kind == G_QX or kind == G_QY:
            # quadrants matter only while the multiplier's quadrant gains differ
            pb = ops[i, C_PAR]
            g0 = p[pb + MUL_GAIN]
            if not (p[pb + MUL_GAIN + 1] == g0 and p[pb + MUL_GAIN + 2] == g0
                    and p[pb + MUL_GAIN + 3] == g0):
                q = modes[ops[i, C_X3]]
                if kind == G_QX:
                    e = -1 if (q & 1) else 1
                    val = v[ops[i, C_X1]]
                else:
                    e = -1 if (q & 2) else 1
                    val = v[ops[i, C_X2]]
        elif kind == G_FG_LO or kind == G_FG_HI:
            seg = modes[ops[i, C_X3]]
            pb = ops[i, C_PAR]
            xin = v[ops[i, C_X1]]
            if kind == G_FG_LO:
                if seg > 0:
                    e = 1
                    val = xin - p[pb + FG_POINTS + seg]
            elif seg < ops[i, C_X2] - 2:
                e = -1
                val = xin - p[pb + FG_POINTS + seg + 1]
        elif kind == G_DIV:
            e = -1
            val = aux[i]
        elif kind == G_WATCH:
            e = modes[gd[j, 3]]
            val = v[gd[j, 2]]
        gval[j] = val
        gexp[j] = e


@njit(cache=True, _nrt=False)
def scan(gd, ops, p, y, v, raw, aux, draw, modes, relay_state, lamp_on, gval, gexp):
    """Every guard's value and expected sign (:func:`guards` over the whole table), as
    the end of a step and a switching's cascade need them.  The generated kernel writes
    this scan out guard by guard (:func:`beac.engine.codegen.scan_source`)."""
    guards(0, gd.shape[0], gd, ops, p, y, v, raw, aux, draw, modes, relay_state, lamp_on,
           gval, gexp)


@njit(cache=True, _nrt=False)
def _set_relay(ops, p, relays, r, target, y, modes, relay_state):
    relay_state[r] = target
    for i in range(ops.shape[0]):
        if ops[i, C_KIND] == OP_INT and ops[i, C_X1] == r and ops[i, C_X2] == target:
            y[ops[i, C_STATE]] = p[ops[i, C_PAR] + INT_IC]
            modes[ops[i, C_MODE]] = 0


@njit(cache=True, _nrt=False)
def _log(ev_t, ev_i, n_ev, t, code, index, value):
    if n_ev < ev_t.shape[0]:
        ev_t[n_ev] = t
        ev_i[n_ev, 0] = code
        ev_i[n_ev, 1] = index
        ev_i[n_ev, 2] = value
    return n_ev + 1


@njit(cache=True, _nrt=False)
def fire(gd, j, t, ops, p, relays, y, modes, relay_state, pend_t, pend_target, lamp_on, lamp_t,
         ev_t, ev_i, n_ev):
    """Resolve guard ``j``'s crossing at time ``t``; returns (n_ev, halt)."""
    kind = gd[j, 0]
    i = gd[j, 1]
    if kind == G_DIV:
        n_ev = _log(ev_t, ev_i, n_ev, t, kind, i, 0)
        return n_ev, True
    if kind == G_AMP_HI or kind == G_AMP_LO:
        m = ops[i, C_MODE]
        if kind == G_AMP_HI:
            modes[m] = 0 if modes[m] == 1 else 1
        else:
            modes[m] = 0 if modes[m] == -1 else -1
        n_ev = _log(ev_t, ev_i, n_ev, t, kind, i, modes[m])
    elif kind == G_LAMP_HI or kind == G_LAMP_LO:
        la = ops[i, C_LAMP]
        out = LAMP_ABOVE if kind == G_LAMP_HI else LAMP_BELOW
        if lamp_on[la] == out:
            lamp_on[la] = LAMP_INSIDE
            n_ev = _log(ev_t, ev_i, n_ev, t, G_LAMP_END, i, 0)
        else:
            if lamp_on[la] == LAMP_DARK:
                lamp_t[la] = t
            lamp_on[la] = out
            n_ev = _log(ev_t, ev_i, n_ev, t, kind, i, out)
    elif kind == G_INT_HI:
        modes[ops[i, C_MODE]] = 1
        y[ops[i, C_STATE]] = p[ops[i, C_PAR] + INT_HI]
        n_ev = _log(ev_t, ev_i, n_ev, t, kind, i, 1)
    elif kind == G_INT_LO:
        modes[ops[i, C_MODE]] = -1
        y[ops[i, C_STATE]] = p[ops[i, C_PAR] + INT_LO]
        n_ev = _log(ev_t, ev_i, n_ev, t, kind, i, -1)
    elif kind == G_INT_REL:
        modes[ops[i, C_MODE]] = 0
        n_ev = _log(ev_t, ev_i, n_ev, t, kind, i, 0)
    elif kind == G_CMP:
        slot = ops[i, C_X1]
        modes[slot] = -modes[slot]
        n_ev = _log(ev_t, ev_i, n_ev, t, kind, i, modes[slot])
        for r in range(relays.shape[0]):
            if relays[r, 0] != i:
                continue
            target = 1 if modes[slot] * relays[r, 1] > 0 else 0
            delay = p[relays[r, 2]]
            if delay > 0.0:
                if target == relay_state[r]:
                    pend_t[r] = np.inf
                else:
                    pend_t[r] = t + delay
                    pend_target[r] = target
            elif target != relay_state[r]:
                _set_relay(ops, p, relays, r, target, y, modes, relay_state)
                n_ev = _log(ev_t, ev_i, n_ev, t, G_RELAY, r, target)
    elif kind == G_QX:
        modes[ops[i, C_X3]] ^= 1
    elif kind == G_QY:
        modes[ops[i, C_X3]] ^= 2
    elif kind == G_FG_LO:
        modes[ops[i, C_X3]] -= 1
    elif kind == G_FG_HI:
        modes[ops[i, C_X3]] += 1
    elif kind == G_WATCH:
        modes[gd[j, 3]] = -modes[gd[j, 3]]
        n_ev = _log(ev_t, ev_i, n_ev, t, kind, j, modes[gd[j, 3]])
    return n_ev, False


@njit(cache=True)
def init_modes(ops, args, seq, gd, relays, p, t, y, modes, relay_state, lamp_on, lamp_t, v, raw,
               aux, dy, draw):
    """Choose every mode consistently with the present state (start or restart)."""
    n = y.shape[0]
    for _ in range(3):
        evaluate_init(ops, args, seq, 0, FULL, p, y, modes, relay_state, v, raw, aux, dy, draw,
                      True)
        for r in range(relays.shape[0]):
            slot = ops[relays[r, 0], C_X1]
            target = 1 if modes[slot] * relays[r, 1] > 0 else 0
            if target != relay_state[r]:
                relay_state[r] = target
            for i in range(ops.shape[0]):
                if (ops[i, C_KIND] == OP_INT and ops[i, C_X1] == r
                        and ops[i, C_X2] == relay_state[r]):
                    y[ops[i, C_STATE]] = p[ops[i, C_PAR] + INT_IC]
    # comparators sitting exactly at zero take the side their input is heading to
    evaluate(ops, args, seq, 0, FULL, p, y, modes, relay_state, v, raw, aux, dy, draw, False)
    ytry = y.copy()
    for s in range(n):
        ytry[s] = y[s] + 1e-7 * dy[s]
    aux2 = aux.copy()
    v2 = v.copy()
    raw2 = raw.copy()
    dy2 = dy.copy()
    dr2 = draw.copy()
    m2 = modes.copy()
    evaluate(ops, args, seq, 0, FULL, p, ytry, m2, relay_state, v2, raw2, aux2, dy2, dr2, False)
    for i in range(ops.shape[0]):
        if ops[i, C_KIND] == OP_HG and aux[i] == 0.0:
            modes[ops[i, C_X1]] = -1 if aux2[i] < 0.0 else 1
    for r in range(relays.shape[0]):
        slot = ops[relays[r, 0], C_X1]
        target = 1 if modes[slot] * relays[r, 1] > 0 else 0
        relay_state[r] = target
    gv = np.zeros(gd.shape[0])
    ge = np.zeros(gd.shape[0], np.int64)
    for j in range(gd.shape[0]):
        if gd[j, 0] == G_WATCH:
            modes[gd[j, 3]] = 1
    guards(0, gd.shape[0], gd, ops, p, y, v, raw, aux, draw, modes, relay_state, lamp_on, gv, ge)
    for j in range(gd.shape[0]):
        if gd[j, 0] == G_WATCH:
            modes[gd[j, 3]] = -1 if gv[j] < 0.0 else 1
    evaluate(ops, args, seq, 0, FULL, p, y, modes, relay_state, v, raw, aux, dy, draw, False)
    for i in range(ops.shape[0]):
        la = ops[i, C_LAMP]
        if la < 0:
            continue
        r = raw[ops[i, C_OUT]]
        if abs(r) > LINEAR:
            if lamp_on[la] == LAMP_DARK:
                lamp_t[la] = t
            lamp_on[la] = LAMP_ABOVE if r > 0.0 else LAMP_BELOW
        elif lamp_on[la] != LAMP_DARK:
            lamp_on[la] = LAMP_INSIDE


@njit(cache=True, _nrt=False)
def _rms_norm(x, scale):
    acc = 0.0
    for i in range(x.shape[0]):
        q = x[i] / scale[i]
        acc += q * q
    return np.sqrt(acc / max(x.shape[0], 1))


@njit(cache=True)
def initial_step(ops, args, seq, p, t, y, f, modes, relay_state, rtol, atol, max_step, v, raw, aux,
                 dyt, dr):
    n = y.shape[0]
    if n == 0:
        return max_step
    scale = np.empty(n)
    for i in range(n):
        scale[i] = atol + abs(y[i]) * rtol
    d0 = _rms_norm(y, scale)
    d1 = _rms_norm(f, scale)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = min(h0, max_step)
    y1 = y + h0 * f
    evaluate(ops, args, seq, 0, FULL, p, y1, modes, relay_state, v, raw, aux, dyt, dr, False)
    diff = np.empty(n)
    for i in range(n):
        diff[i] = dyt[i] - f[i]
    d2 = _rms_norm(diff, scale) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 8.0)
    return min(100.0 * h0, h1, max_step)


@njit(cache=True, _nrt=False)
def _stages(s0, s1, y0, h, A, K, ytmp, ops, args, seq, p, modes, relay_state, v, raw, aux, dyt,
            dr):
    """Runge–Kutta stages ``s0 .. s1-1``: K[s] = f(y0 + h * sum_j A[s, j] K[j]).

    One call for all the stages of a step: a numba call that passes this many
    arrays costs about half a network evaluation.
    """
    n = y0.shape[0]
    for s in range(s0, s1):
        for i in range(n):
            acc = 0.0
            for j in range(s):
                acc += A[s, j] * K[j, i]
            ytmp[i] = y0[i] + h * acc
        evaluate(ops, args, seq, 0, FULL, p, ytmp, modes, relay_state, v, raw, aux, dyt, dr,
                 False)
        for i in range(n):
            K[s, i] = dyt[i]


@njit(cache=True, _nrt=False)
def _combine(y0, h, B, K, ynew):
    """The step's end ``ynew = y0 + h * sum_j B[j] K[j]``; False if it is not finite.

    (A stage that is not finite makes ``ynew`` not finite through its term, even where
    its weight is zero: the generated kernel relies on this.)"""
    finite = True
    for i in range(y0.shape[0]):
        acc = 0.0
        for j in range(N_STAGES):
            acc += B[j] * K[j, i]
        ynew[i] = y0[i] + h * acc
        if not np.isfinite(ynew[i]):
            finite = False
    return finite


@njit(cache=True, _nrt=False)
def _error(y0, ynew, K, E3, E5, rtol, atol):
    """The sums of squares of the 5th- and 3rd-order error estimates, scaled."""
    e5 = 0.0
    e3 = 0.0
    for i in range(y0.shape[0]):
        sc = atol + max(abs(y0[i]), abs(ynew[i])) * rtol
        a5 = 0.0
        a3 = 0.0
        for j in range(N_STAGES + 1):
            a5 += E5[j] * K[j, i]
            a3 += E3[j] * K[j, i]
        e5 += (a5 / sc) ** 2
        e3 += (a3 / sc) ** 2
    return e5, e3


@njit(cache=True, _nrt=False)
def _dense(ops, args, seq, p, modes, relay_state, t0, h, y0, y1, f0, f1, K, F, v, raw, aux, dyt, dr,
           A, C, D, yt):
    """Build the 7th-order interpolant of the step (three extra stages)."""
    n = y0.shape[0]
    _stages(N_STAGES + 1, N_STAGES_EXT, y0, h, A, K, yt, ops, args, seq, p, modes, relay_state,
            v, raw, aux, dyt, dr)
    for i in range(n):
        dyv = y1[i] - y0[i]
        F[0, i] = dyv
        F[1, i] = h * f0[i] - dyv
        F[2, i] = 2.0 * dyv - h * (f1[i] + f0[i])
        for r in range(4):
            acc = 0.0
            for j in range(N_STAGES_EXT):
                acc += D[r, j] * K[j, i]
            F[3 + r, i] = h * acc


@njit(cache=True, _nrt=False)
def interp(t, t0, h, y0, F, out):
    x = (t - t0) / h
    n = y0.shape[0]
    for i in range(n):
        acc = F[6, i]
        acc = F[5, i] + acc * x
        acc = F[4, i] + acc * (1.0 - x)
        acc = F[3, i] + acc * x
        acc = F[2, i] + acc * (1.0 - x)
        acc = F[1, i] + acc * x
        acc = F[0, i] + acc * (1.0 - x)
        out[i] = y0[i] + acc * x


@njit(cache=True, _nrt=False)
def _guard_at(tq, j, gd, ops, args, seq, p, t0, h, y0, F, modes, relay_state, lamp_on, yq, v,
              raw, aux, dyt, dr, gv, ge):
    """Guard ``j``'s value at ``tq`` on the dense segment (its cone evaluated only)."""
    interp(tq, t0, h, y0, F, yq)
    evaluate(ops, args, seq, gd[j, G_C0], gd[j, G_C1], p, yq, modes, relay_state, v, raw, aux,
             dyt, dr, False)
    guards(j, j + 1, gd, ops, p, yq, v, raw, aux, dr, modes, relay_state, lamp_on, gv, ge)
    return gv[j]


@njit(cache=True, _nrt=False)
def locate(j, expect, ta, tb, fa0, gb, gd, ops, args, seq, p, t0, h, y0, F, modes, relay_state,
           lamp_on, yq, v, raw, aux, dyt, dr, gv, ge):
    """Regula falsi with the Anderson–Björck modification; returns the first time on the
    crossed side and the last on the expected side, which bracket the root within the
    tolerance.  ``fa0`` is the guard's value at ``ta`` when known (NaN: probe it).

    Plain regula falsi keeps one end of the bracket while the other creeps up on the
    root.  When the same end is kept twice running, the value kept there is scaled by
    ``m = 1 - f_new / f_old`` (by one half when that is not positive), which makes the
    next secant fall past the root (Anderson and Björck, BIT 13, 1973).  On pescara's
    crossings this takes 5.7 probes where Illinois' halving took 6.4.

    The secant often lands within rounding of the root while the bracket's
    other end is still far off; bisecting from there would take forty halvings
    to close the bracket.  So a probe that would fall within ``tol`` of an end
    is put ``tol`` inside it instead: on the far side of a root that close, it
    closes the bracket at once (Dekker's rule).  A nudge that does not cross
    is followed by a bisection, so a root further away costs no extra probes.
    """
    ga = float(expect) * 1e-300
    fa = fa0
    if fa != fa:
        fa = _guard_at(ta, j, gd, ops, args, seq, p, t0, h, y0, F, modes, relay_state, lamp_on,
                       yq, v, raw, aux, dyt, dr, gv, ge)
    if fa * expect <= 0.0:
        fa = ga
    fb = gb
    side = 0
    nudged = False
    tol = 4e-16 * max(abs(ta), abs(tb)) + 1e-15
    for _ in range(100):
        if tb - ta <= tol:
            break
        mid = 0.5 * (ta + tb)
        if nudged or fb == fa or tb - ta <= 4.0 * tol:
            tc = mid
            nudged = False
        else:
            tc = tb - fb * (tb - ta) / (fb - fa)
            if tc != tc:
                tc = mid
            elif tc < ta + tol:
                tc = ta + tol
                nudged = True
            elif tc > tb - tol:
                tc = tb - tol
                nudged = True
        fc = _guard_at(tc, j, gd, ops, args, seq, p, t0, h, y0, F, modes, relay_state, lamp_on, yq,
                       v, raw, aux, dyt, dr, gv, ge)
        if fc * expect < 0.0:
            if side == -1:
                m = 1.0 - fc / fb
                fa *= m if m > 0.0 else 0.5
            tb = tc
            fb = fc
            side = -1
        else:
            if fc == 0.0:
                fc = ga
            if side == 1:
                m = 1.0 - fc / fa
                fb *= m if m > 0.0 else 0.5
            ta = tc
            fa = fc
            side = 1
    return tb, ta


@njit(cache=True, _nrt=False)
def _samples(lim, k_next, sample_dt, t0, h, y0, F, ops, args, seq, p, modes, relay_state, v, raw,
             aux, yq, ytmp, dr, out_t, out_v, n_out):
    """Samples at ``k * sample_dt`` up to ``lim`` from one dense segment, with the modes
    given; returns ``(n_out, k_next)``."""
    n_sig = out_v.shape[1]
    while k_next * sample_dt <= lim and n_out < out_t.shape[0]:
        tk = k_next * sample_dt
        interp(tk, t0, h, y0, F, yq)
        evaluate(ops, args, seq, 0, FULL, p, yq, modes, relay_state, v, raw, aux, ytmp, dr, False)
        out_t[n_out] = tk
        for sidx in range(n_sig):
            out_v[n_out, sidx] = v[sidx]
        n_out += 1
        k_next += 1
    return n_out, k_next


# --- advance, in phases --------------------------------------------------------
# The phases take their arrays in bundles (tuples), in this order:
#   net = (ops, args, seq, gd, relays, p)                 the compiled network and settings
#   tab = (A, B, C, E3, E5, D)                            the Dormand–Prince tableau
#   st  = (y, f, modes, relay_state, pend_t, pend_target, lamp_on, lamp_t, fs, is_,
#          seg_y0, seg_F, seg_modes, seg_relays, pend_g, pass_t)
#                                                         the machine's solver state
#   out = (out_t, out_v, ev_t, ev_i, ev_v)                what one call returns
#   wk  = (v, raw, aux, dyt, dr, yq, K, ytmp, ynew, gnew, gexp, gv1, ge1, snap,
#          gstart, gok, t_act)                            scratch
# ``gstart`` holds every guard's value at the present step's start while ``gok[0]`` is 1
# (the scan that ended the step before it, or a switching's settled cascade): root
# location starts from it instead of probing the step's start again.  ``pass_t`` holds
# the times of the passive crossings (overload lamps) located in the dense
# segment and not yet logged (``is_[I_NPASS]`` of them; inf elsewhere).
# The counts of samples and events a call has written are ``is_[I_NOUT]`` and
# ``is_[I_NEV]``.  None of the phases allocates, and they compile without reference
# counting.  A call still passes every array of a bundle as seven or nine words on the
# stack.  The scratch arrays packed as the rows of two matrices (three arrays instead of
# seventeen, their views made in each phase) took 2 % off pescara's second tier but added
# 27 % to its first (measured, cause not found), so they stay separate arrays.

@njit(cache=True)
def scratch(n, n_sig, n_ops, n_g):
    """The scratch bundle ``wk`` of one call (see above)."""
    return (np.zeros(n_sig), np.zeros(n_sig), np.zeros(n_ops), np.zeros(n), np.zeros(n),
            np.zeros(n), np.zeros((N_STAGES_EXT, n)), np.zeros(n), np.zeros(n),
            np.zeros(n_g), np.zeros(n_g, np.int64), np.zeros(n_g), np.zeros(n_g, np.int64),
            np.zeros(n_sig), np.zeros(n_g), np.zeros(1, np.int64), np.zeros(n_g))


@njit(cache=True, _nrt=False)
def _sample(lim, modes, relay_state, net, st, wk, out, sample_dt):
    """Samples on the grid ``k * sample_dt`` up to ``lim`` from the dense segment, with
    the modes given; False when the sample buffer is full."""
    ops, args, seq, gd, relays, p = net
    fs, is_, seg_y0, seg_F = st[8], st[9], st[10], st[11]
    v, raw, aux, dr, yq, ytmp = wk[0], wk[1], wk[2], wk[4], wk[5], wk[7]
    out_t, out_v = out[0], out[1]
    n_out, is_[I_NEXT_K] = _samples(lim, is_[I_NEXT_K], sample_dt, fs[F_SEG_T0], fs[F_SEG_H],
                                    seg_y0, seg_F, ops, args, seq, p, modes, relay_state, v,
                                    raw, aux, yq, ytmp, dr, out_t, out_v, is_[I_NOUT])
    is_[I_NOUT] = n_out
    return n_out < out_t.shape[0]


@njit(cache=True, _nrt=False)
def _snapshot(first, n_ev, snap, ev_v):
    for q in range(first, min(n_ev, ev_v.shape[0])):
        for sidx in range(snap.shape[0]):
            ev_v[q, sidx] = snap[sidx]


@njit(cache=True, _nrt=False)
def _keep_start(wk, valid, g):
    """The guards' values ``g`` (a scan at the point the next step starts from, with its
    modes) become ``gstart`` when ``valid``; otherwise the next location probes it."""
    gstart, gok = wk[14], wk[15]
    if valid:
        for j in range(gstart.shape[0]):
            gstart[j] = g[j]
        gok[0] = 1
    else:
        gok[0] = 0


@njit(cache=True, _nrt=False)
def _resolve(net, st, wk, out, sample_dt):
    """Fire the guards and relays pending at ``fs[F_PEND_T]``, settle what they set off
    at that instant, and take the derivatives after them.  Returns ``ST_GO`` or why the
    call must stop."""
    ops, args, seq, gd, relays, p = net
    (y, f, modes, relay_state, pend_t, pend_target, lamp_on, lamp_t, fs, is_, seg_y0, seg_F,
     seg_modes, seg_relays, pend_g, pass_t) = st
    v, raw, aux, dyt, dr, yq, K, ytmp, ynew, gnew, gexp, gv1, ge1, snap, gstart, gok, t_act = wk
    ev_t, ev_i, ev_v = out[2], out[3], out[4]
    n_g = gd.shape[0]
    te = fs[F_PEND_T]
    gok[0] = 0
    # samples up to the event come from the segment that found it, with the modes in
    # force before it (a call that ended between them left them unsampled)
    if (sample_dt > 0.0 and is_[I_SEG_OK] == 1
            and not _sample(te, modes, relay_state, net, st, wk, out, sample_dt)):
        return ST_SAMPLES_FULL
    if te - fs[F_LAST_EV] <= 1e-12 * max(1.0, abs(te)):
        is_[I_CHATTER] += 1
    else:
        is_[I_CHATTER] = 0
    fs[F_LAST_EV] = te
    if is_[I_CHATTER] > CHATTER_LIMIT:
        return ST_HALT_CHATTER
    # every event of this instant carries the signals just before it
    evaluate(ops, args, seq, 0, FULL, p, y, modes, relay_state, v, raw, aux, dyt, dr, False)
    for sidx in range(snap.shape[0]):
        snap[sidx] = v[sidx]
    n_ev = is_[I_NEV]
    n_ev0 = n_ev
    for q in range(is_[I_NPEND]):
        j = pend_g[q]
        if j < 0:
            r = -j - 1
            if pend_t[r] <= te:
                pend_t[r] = np.inf
                _set_relay(ops, p, relays, r, pend_target[r], y, modes, relay_state)
                n_ev = _log(ev_t, ev_i, n_ev, te, G_RELAY, r, pend_target[r])
            continue
        n_ev, halt = fire(gd, j, te, ops, p, relays, y, modes, relay_state, pend_t,
                          pend_target, lamp_on, lamp_t, ev_t, ev_i, n_ev)
        if halt:
            is_[I_HALT_EL] = gd[j, 1]
            is_[I_NPEND] = 0
            is_[I_NEV] = n_ev
            _snapshot(n_ev0, n_ev, snap, ev_v)     # the halting events carry theirs too
            return ST_HALT_DIVISOR
    is_[I_NPEND] = 0
    _snapshot(n_ev0, n_ev, snap, ev_v)
    n_ev0 = n_ev
    # cascades: anything now on the wrong side fires at the same instant
    settled = False
    for _ in range(MAX_CASCADE):
        evaluate(ops, args, seq, 0, FULL, p, y, modes, relay_state, v, raw, aux, dyt, dr, False)
        scan(gd, ops, p, y, v, raw, aux, dr, modes, relay_state, lamp_on, gv1, ge1)
        fired = False
        for j in range(n_g):
            if gv1[j] * ge1[j] < 0.0:
                n_ev, halt = fire(gd, j, te, ops, p, relays, y, modes, relay_state, pend_t,
                                  pend_target, lamp_on, lamp_t, ev_t, ev_i, n_ev)
                if halt:
                    is_[I_HALT_EL] = gd[j, 1]
                    is_[I_NEV] = n_ev
                    _snapshot(n_ev0, n_ev, snap, ev_v)
                    return ST_HALT_DIVISOR
                fired = True
                break
        if not fired:
            settled = True
            break
    _snapshot(n_ev0, n_ev, snap, ev_v)
    is_[I_NEV] = n_ev
    _keep_start(wk, settled, gv1)
    # the derivatives after the switching (the cascade's last evaluation, unless it ran
    # out); the step goes on with the size it had (it was not grown across the
    # switching: see _advance_point)
    if settled:
        for i in range(y.shape[0]):
            f[i] = dyt[i]
    else:
        evaluate(ops, args, seq, 0, FULL, p, y, modes, relay_state, v, raw, aux, f, dr, False)
        is_[I_NRHS] += 1
    if n_ev >= ev_t.shape[0]:
        return ST_EVENTS_FULL
    return ST_GO


@njit(cache=True, _nrt=False)
def _step_factor(err_norm):
    """``SAFETY * err_norm ** (-1/8)``: the step-size controller's factor (the error
    estimate is of order 8), the eighth root taken as three square roots, which cost less
    than ``pow`` (about 3 % of pescara's kernel time)."""
    return SAFETY / np.sqrt(np.sqrt(np.sqrt(err_norm)))


@njit(cache=True, _nrt=False)
def _try_step(net, tab, st, wk, rtol, atol, max_step):
    """One accepted Dormand–Prince step from ``fs[F_T]`` (its end point in ``ynew``, the
    stages in ``K``, the end's derivatives in ``dyt``), or a zero-length step onto a
    delayed relay's time (``ST_RELAY_NOW``: its switching is made pending).

    Returns ``(status, h, factor, relay_cut, t_relay)``: the step's length, the factor of
    the next step's size, and whether the step was cut to end on a relay's time."""
    ops, args, seq, gd, relays, p = net
    A, B, C, E3, E5, D = tab
    (y, f, modes, relay_state, pend_t, pend_target, lamp_on, lamp_t, fs, is_, seg_y0, seg_F,
     seg_modes, seg_relays, pend_g, pass_t) = st
    v, raw, aux, dyt, dr, yq, K, ytmp, ynew, gnew, gexp, gv1, ge1, snap, gstart, gok, t_act = wk
    n = y.shape[0]
    t = fs[F_T]
    h = min(fs[F_H], max_step)
    # a delayed relay switching is a time event: end the step on it
    t_relay = np.inf
    for r in range(relays.shape[0]):
        if pend_t[r] < t_relay:
            t_relay = pend_t[r]
    relay_cut = False
    if t_relay < t + h:
        h = t_relay - t
        relay_cut = True
    accepted = False
    rejected = False
    err_norm = 0.0
    while not accepted:
        if h <= 1e-14 * max(1.0, abs(t)):
            if relay_cut and h >= 0.0:
                # the relay time is (numerically) now
                break
            return ST_HALT_STEP, h, 1.0, relay_cut, t_relay
        for i in range(n):
            K[0, i] = f[i]
        _stages(1, N_STAGES, y, h, A, K, ytmp, ops, args, seq, p, modes, relay_state, v, raw,
                aux, dyt, dr)
        finite = _combine(y, h, B, K, ynew)
        is_[I_NRHS] += N_STAGES - 1
        if not finite:
            h *= MIN_FACTOR
            relay_cut = False
            is_[I_NREJ] += 1
            continue
        evaluate(ops, args, seq, 0, FULL, p, ynew, modes, relay_state, v, raw, aux, dyt, dr,
                 False)
        is_[I_NRHS] += 1
        for i in range(n):
            K[N_STAGES, i] = dyt[i]
        e5, e3 = _error(y, ynew, K, E3, E5, rtol, atol)
        if e5 == 0.0:
            # (a state decayed to ~1e-170 V squares to zero here, and 0.01 * e3 can
            # underflow with it: the error is zero, not 0 / 0)
            err_norm = 0.0
        else:
            den = e5 + 0.01 * e3
            err_norm = abs(h) * e5 / np.sqrt(den * max(n, 1))
        if err_norm < 1.0:
            accepted = True
        else:
            h *= max(MIN_FACTOR, _step_factor(err_norm))
            relay_cut = False
            rejected = True
            is_[I_NREJ] += 1
    if not accepted:
        # zero-length step onto a relay time: resolve it now
        is_[I_NPEND] = 0
        for r in range(relays.shape[0]):
            if pend_t[r] <= t_relay:
                pend_g[is_[I_NPEND]] = -r - 1
                is_[I_NPEND] += 1
        fs[F_PEND_T] = t
        return ST_RELAY_NOW, h, 1.0, relay_cut, t_relay
    is_[I_NSTEP] += 1
    if err_norm == 0.0:
        factor = MAX_FACTOR
    else:
        factor = min(MAX_FACTOR, _step_factor(err_norm))
    if rejected:
        # do not grow right after a rejection (as SciPy's RK solvers do)
        factor = min(1.0, factor)
    return ST_GO, h, factor, relay_cut, t_relay


@njit(cache=True, _nrt=False)
def _detect(net, st, wk):
    """The guards at the end of the step (``v``, ``raw``, ``aux``, ``dyt`` hold its
    values): True if any has left the side its mode expects."""
    ops, args, seq, gd, relays, p = net
    modes, relay_state, lamp_on = st[2], st[3], st[6]
    v, raw, aux, dr, ynew, gnew, gexp = wk[0], wk[1], wk[2], wk[4], wk[8], wk[9], wk[10]
    scan(gd, ops, p, ynew, v, raw, aux, dr, modes, relay_state, lamp_on, gnew, gexp)
    for j in range(gd.shape[0]):  # noqa: SIM110 (a loop numba compiles tightly)
        if gnew[j] * gexp[j] < 0.0:
            return True
    return False


@njit(cache=True, _nrt=False)
def _keep_segment(net, tab, st, wk, t, h, dense):
    """The step becomes the dense segment: its start, modes and (when something will be
    read inside it) its 7th-order interpolant."""
    ops, args, seq, gd, relays, p = net
    A, C, D = tab[0], tab[2], tab[5]
    (y, f, modes, relay_state, pend_t, pend_target, lamp_on, lamp_t, fs, is_, seg_y0, seg_F,
     seg_modes, seg_relays, pend_g, pass_t) = st
    v, raw, aux, dyt, dr, yq, K, ytmp, ynew = wk[:9]
    for i in range(y.shape[0]):
        seg_y0[i] = y[i]
    for m in range(modes.shape[0]):
        seg_modes[m] = modes[m]
    for r in range(relay_state.shape[0]):
        seg_relays[r] = relay_state[r]
    fs[F_SEG_T0] = t
    fs[F_SEG_H] = h
    if dense:
        _dense(ops, args, seq, p, modes, relay_state, t, h, y, ynew, f, dyt, K, seg_F, v, raw,
               aux, yq, dr, A, C, D, ytmp)
        is_[I_NRHS] += 3


@njit(cache=True, _nrt=False)
def _passive(kind):
    """A guard whose crossing changes no derivative and no mode: an overload lamp's (it
    lights, or goes inside the range again, and is logged).  Its crossing is logged where
    it lies, inside the step, which is not cut there (see :func:`_fire_passive`): the
    steps of a run that overloads are the steps it would take without its lamps.

    A watch changes nothing either, but cutting the steps at its crossings is what holds a
    decayed solution's phase below atol (Fig. 6's zero crossings every half period, half
    an hour on), so its crossings stay switchings."""
    return kind == G_LAMP_HI or kind == G_LAMP_LO


@njit(cache=True, _nrt=False)
def _crossing(net, st, wk, j, t, h, t_hi, probe, t_lo):
    """Guard ``j``'s crossing inside the step, located on the interpolant in
    ``[t, t_hi]``; with ``probe`` (``t_hi`` before the step's end) only if the guard has
    crossed by ``t_hi`` (inf: it has not).  Returns the crossing's bracket as
    :func:`locate` does.

    ``t_lo`` (``-inf``: none) is the other end of the bracket of a crossing already
    located at ``t_hi``.  Guards that watch one quantity (a limited integrator's input
    and the comparators of its valves) cross together: a guard still on its expected
    side at ``t_lo`` has its root in that bracket too, found with two probes instead of
    a location of its own (about five)."""
    ops, args, seq, gd, relays, p = net
    y, modes, relay_state, lamp_on, seg_F = st[0], st[2], st[3], st[6], st[11]
    v, raw, aux, dr, yq, ytmp, gnew, gexp, gv1, ge1 = (wk[0], wk[1], wk[2], wk[4], wk[5],
                                                       wk[7], wk[9], wk[10], wk[11], wk[12])
    e = gexp[j]
    g_hi = gnew[j]
    if probe:
        g_hi = _guard_at(t_hi, j, gd, ops, args, seq, p, t, h, y, seg_F, modes, relay_state,
                         lamp_on, yq, v, raw, aux, ytmp, dr, gv1, ge1)
        if g_hi * e >= 0.0:
            return np.inf, t_hi
        if t_lo > t:
            g_lo = _guard_at(t_lo, j, gd, ops, args, seq, p, t, h, y, seg_F, modes,
                             relay_state, lamp_on, yq, v, raw, aux, ytmp, dr, gv1, ge1)
            if g_lo * e >= 0.0:
                return locate(j, e, t_lo, t_hi, g_lo, g_hi, gd, ops, args, seq, p, t, h, y,
                              seg_F, modes, relay_state, lamp_on, yq, v, raw, aux, ytmp, dr,
                              gv1, ge1)
            t_hi = t_lo
            g_hi = g_lo
    return locate(j, e, t, t_hi, wk[14][j] if wk[15][0] == 1 else np.nan, g_hi, gd, ops,
                  args, seq, p, t, h, y, seg_F, modes, relay_state, lamp_on, yq, v, raw, aux,
                  ytmp, dr, gv1, ge1)


@njit(cache=True, _nrt=False)
def _locate(net, st, wk, t, h, t_new):
    """The earliest crossing of an active guard inside the step (each crossed guard
    located on the interpolant); the guards that cross then become pending.  The passive
    guards that cross before it are located too, their times kept in ``pass_t``.
    Returns the active crossing's time (inf: none)."""
    gd = net[3]
    is_, pend_g, pass_t = st[9], st[14], st[15]
    gnew, gexp, t_act = wk[9], wk[10], wk[16]
    n_g = gd.shape[0]
    t_first = np.inf
    t_lo = -np.inf
    for j in range(n_g):
        t_act[j] = np.inf
        if _passive(gd[j, 0]) or gnew[j] * gexp[j] >= 0.0:
            continue
        # a crossing already found: this guard matters only if it has crossed by then,
        # and then its root lies in [t, t_first]
        found = t_first < np.inf
        tj, lo = _crossing(net, st, wk, j, t, h, t_first if found else t_new, found, t_lo)
        t_act[j] = tj
        if tj < t_first:
            t_first = tj
            t_lo = lo
    tol = 1e-12 * max(1.0, abs(t_first))
    is_[I_NPEND] = 0
    for j in range(n_g if t_first < np.inf else 0):
        if t_act[j] <= t_first + tol:
            pend_g[is_[I_NPEND]] = j
            is_[I_NPEND] += 1
    # the passive crossings up to the step's end or the active crossing
    is_[I_NPASS] = 0
    t_hi = min(t_first, t_new)
    for j in range(n_g):
        pass_t[j] = np.inf
        if not _passive(gd[j, 0]) or gnew[j] * gexp[j] >= 0.0:
            continue
        pass_t[j], _ = _crossing(net, st, wk, j, t, h, t_hi, t_hi < t_new,
                                 t_lo if t_hi == t_first else -np.inf)
        if pass_t[j] < np.inf:
            is_[I_NPASS] += 1
    return t_first


@njit(cache=True, _nrt=False)
def _fire_passive(net, st, wk, out, limit):
    """Log the passive crossings located in the dense segment up to ``limit``, in time
    order, each with the signals at its time; the step goes on as taken.

    A lamp lit here may go out again before the segment ends: after each crossing the
    lamp's two guards are checked again at the segment's end, and a second crossing is
    located in the rest of the segment.  What lies past
    ``limit`` (the call's end) stays in ``pass_t`` for the next call, which logs it
    first, so a run gives the same events however it is cut into calls."""
    ops, args, seq, gd, relays, p = net
    (y, f, modes, relay_state, pend_t, pend_target, lamp_on, lamp_t, fs, is_, seg_y0, seg_F,
     seg_modes, seg_relays, pend_g, pass_t) = st
    v, raw, aux, dr, yq, ytmp, gv1, ge1 = wk[0], wk[1], wk[2], wk[4], wk[5], wk[7], wk[11], \
        wk[12]
    ev_t, ev_i, ev_v = out[2], out[3], out[4]
    n_g = gd.shape[0]
    t0, h, t_hi = fs[F_SEG_T0], fs[F_SEG_H], fs[F_SEG_END]
    while is_[I_NPASS] > 0 and is_[I_NEV] < ev_t.shape[0] - 2:
        jb = -1
        tb = np.inf
        for j in range(n_g):
            if pass_t[j] < tb:
                tb = pass_t[j]
                jb = j
        if jb < 0 or tb > limit:
            break
        pass_t[jb] = np.inf
        is_[I_NPASS] -= 1
        interp(tb, t0, h, seg_y0, seg_F, yq)
        evaluate(ops, args, seq, 0, FULL, p, yq, seg_modes, seg_relays, v, raw, aux, ytmp, dr,
                 False)
        n0 = is_[I_NEV]
        for sidx in range(ev_v.shape[1]):
            ev_v[n0, sidx] = v[sidx]
        is_[I_NEV], _ = fire(gd, jb, tb, ops, p, relays, y, modes, relay_state, pend_t,
                             pend_target, lamp_on, lamp_t, ev_t, ev_i, n0)
        # the lamp's two guards may cross again before t_hi (the sides they now expect
        # follow from the lamp alone: guards() gives them, whatever the values it reads)
        for k in range(n_g if tb < t_hi else 0):
            if gd[k, 1] != gd[jb, 1] or not _passive(gd[k, 0]) or pass_t[k] < np.inf:
                continue
            guards(k, k + 1, gd, ops, p, y, v, raw, aux, dr, modes, relay_state, lamp_on, gv1,
                   ge1)
            e = ge1[k]
            if e == 0:
                continue
            g_hi = _guard_at(t_hi, k, gd, ops, args, seq, p, t0, h, seg_y0, seg_F, seg_modes,
                             seg_relays, lamp_on, yq, v, raw, aux, ytmp, dr, gv1, ge1)
            if g_hi * e < 0.0:
                pass_t[k], _ = locate(k, e, tb, t_hi, np.nan, g_hi, gd, ops, args, seq, p, t0,
                                      h, seg_y0, seg_F, seg_modes, seg_relays, lamp_on, yq, v,
                                      raw, aux, ytmp, dr, gv1, ge1)
                is_[I_NPASS] += 1


@njit(cache=True, _nrt=False)
def _advance_point(st, wk, t, h, t_cut, t_new, factor, relay_cut):
    """Move the integrator's point to the end of the segment, and size the next step."""
    y, f, fs, is_, seg_F = st[0], st[1], st[8], st[9], st[11]
    dyt, yq, ynew = wk[3], wk[5], wk[8]
    if t_cut < t_new:
        interp(t_cut, t, h, y, seg_F, yq)
        for i in range(y.shape[0]):
            y[i] = yq[i]
    else:
        for i in range(y.shape[0]):
            y[i] = ynew[i]
            f[i] = dyt[i]
    fs[F_T] = t_cut
    fs[F_H] = h * factor if not relay_cut else max(fs[F_H], h)
    if is_[I_NPEND] > 0:
        fs[F_PEND_T] = t_cut
        # the derivatives jump at a switching: the step does not grow across it (a fresh
        # initial-step estimate there cost more evaluations than the rejections it saved)
        if fs[F_H] > h:
            fs[F_H] = h


@njit(cache=True, nogil=True)
def advance(net, tab, st, out, t_end, sample_dt, rtol, atol, max_step):
    """Advance the machine until its solution covers ``t_end``.

    Returns ``(n_samples, n_events, status)``.  Samples are taken at the absolute
    times ``k * sample_dt``; events are logged with their exact time.  Each pass
    resolves a pending switching (:func:`_resolve`), then takes one accepted step
    (:func:`_try_step`), checks the guards at its end (:func:`_detect`), keeps it as the
    dense segment (:func:`_keep_segment`), locates the earliest crossing in it
    (:func:`_locate`), samples it (:func:`_sample`) and moves on to its end or to the
    crossing (:func:`_advance_point`).

    It runs without Python's global lock: a server's event loop goes on serving while a
    session's chunk is computed in a thread, and two sessions compute on two cores.  The
    arrays are the caller's alone while it runs (a session's changes wait for its chunk).
    """
    ops, gd, relays = net[0], net[3], net[4]
    (y, f, modes, relay_state, pend_t, pend_target, lamp_on, lamp_t, fs, is_, seg_y0, seg_F,
     seg_modes, seg_relays, pend_g, pass_t) = st
    out_t, ev_t = out[0], out[2]
    wk = scratch(y.shape[0], out[1].shape[1], ops.shape[0], gd.shape[0])
    is_[I_NOUT] = 0
    is_[I_NEV] = 0
    cap_out = out_t.shape[0]
    cap_ev = ev_t.shape[0]

    # the previous call's last segment may reach past its t_end: the samples it owes
    # come from that segment, with its modes, exactly as one long call takes them
    if (sample_dt > 0.0 and is_[I_SEG_OK] == 1
            and not _sample(min(fs[F_SEG_END], t_end), seg_modes, seg_relays, net, st, wk,
                            out, sample_dt)):
        return is_[I_NOUT], is_[I_NEV], ST_SAMPLES_FULL
    # and the passive crossings it owes, as the call that took it would have logged them
    if is_[I_NPASS] > 0 and is_[I_SEG_OK] == 1:
        _fire_passive(net, st, wk, out, min(fs[F_SEG_END], t_end))

    while True:
        # an event located by the previous step (or call); one past t_end waits for the
        # next call, since a setting may change first
        if is_[I_NPEND] > 0 and fs[F_PEND_T] <= t_end:
            status = _resolve(net, st, wk, out, sample_dt)
            if status != ST_GO:
                return is_[I_NOUT], is_[I_NEV], status
        # the segment already covers t_end: report and stop
        if is_[I_SEG_OK] == 1 and fs[F_SEG_END] >= t_end:
            return is_[I_NOUT], is_[I_NEV], ST_DONE
        if is_[I_NEV] >= cap_ev - 64:
            return is_[I_NOUT], is_[I_NEV], ST_EVENTS_FULL
        if is_[I_NOUT] >= cap_out:
            return is_[I_NOUT], is_[I_NEV], ST_SAMPLES_FULL
        if is_[I_NPASS] > 0:
            # passive crossings located just past the segment's end (rounding): the next
            # step finds them again
            for j in range(pass_t.shape[0]):
                pass_t[j] = np.inf
            is_[I_NPASS] = 0
        t = fs[F_T]
        status, h, factor, relay_cut, t_relay = _try_step(net, tab, st, wk, rtol, atol,
                                                          max_step)
        if status == ST_RELAY_NOW:
            continue
        if status != ST_GO:
            return is_[I_NOUT], is_[I_NEV], status
        t_new = t + h
        any_cross = _detect(net, st, wk)
        dense = (any_cross or t_new >= t_end
                 or (sample_dt > 0.0 and is_[I_NEXT_K] * sample_dt <= t_new))
        _keep_segment(net, tab, st, wk, t, h, dense)
        t_first = _locate(net, st, wk, t, h, t_new) if any_cross else np.inf
        active = t_first < np.inf
        t_cut = t_first if active else t_new
        if relay_cut and t_cut >= t_relay:
            if not active:
                is_[I_NPEND] = 0
                t_cut = t_relay
            for r in range(relays.shape[0]):
                if pend_t[r] <= t_relay:
                    pend_g[is_[I_NPEND]] = -r - 1
                    is_[I_NPEND] += 1
        fs[F_SEG_END] = t_cut
        is_[I_SEG_OK] = 1
        if sample_dt > 0.0 and is_[I_NEXT_K] * sample_dt <= min(t_cut, t_end):
            # (only when a sample is due: a call passes every array of four bundles)
            _sample(min(t_cut, t_end), modes, relay_state, net, st, wk, out, sample_dt)
        _advance_point(st, wk, t, h, t_cut, t_new, factor, relay_cut)
        _keep_start(wk, is_[I_NPEND] == 0, wk[9])
        if is_[I_NPASS] > 0:
            _fire_passive(net, st, wk, out, min(t_cut, t_end))


@njit(cache=True, nogil=True)
def advance_lanes(net, P, tab, st, out, t_end, sample_dt, rtol, atol, max_step, res):
    """Advance several machines of one network, its *lanes*, each until its solution
    covers ``t_end``: one call for a sweep's points, so that they share the call's cost.

    ``net`` is ``advance``'s network bundle without its parameter vector; lane ``k`` has
    the parameters ``P[k]``, the state ``st[i][k]`` and the outputs ``out[i][k]`` (each of
    ``advance``'s arrays with a leading lane axis).  A lane runs when ``res[k, 2]`` is
    ``ST_GO`` on entry; it leaves ``advance``'s ``(n_samples, n_events, status)`` in
    ``res[k]``.  Each lane is ``advance`` itself, on its own arrays, so that a lane's
    steps, events and samples are those of a single run, bit for bit.
    """
    for k in range(P.shape[0]):
        if res[k, 2] != ST_GO:
            continue
        n_out, n_ev, status = advance(
            (net[0], net[1], net[2], net[3], net[4], P[k]), tab,
            (st[0][k], st[1][k], st[2][k], st[3][k], st[4][k], st[5][k], st[6][k], st[7][k],
             st[8][k], st[9][k], st[10][k], st[11][k], st[12][k], st[13][k], st[14][k],
             st[15][k]),
            (out[0][k], out[1][k], out[2][k], out[3][k], out[4][k]),
            t_end, sample_dt, rtol, atol, max_step)
        res[k, 0] = n_out
        res[k, 1] = n_ev
        res[k, 2] = status


@njit(cache=True)
def state_at(t, fs, seg_y0, seg_F, out):
    """The state at ``t`` inside the current segment (dense output)."""
    interp(t, fs[F_SEG_T0], fs[F_SEG_H], seg_y0, seg_F, out)


@njit(cache=True)
def signals(ops, args, seq, p, y, modes, relay_state, n_sig):
    v = np.zeros(n_sig)
    raw = np.zeros(n_sig)
    aux = np.zeros(ops.shape[0])
    dy = np.zeros(y.shape[0])
    dr = np.zeros(y.shape[0])
    evaluate(ops, args, seq, 0, FULL, p, y, modes, relay_state, v, raw, aux, dy, dr, False)
    return v, dy


@njit(cache=True)
def time_rhs(ops, args, seq, p, y, modes, relay_state, n_sig, repeat):
    """Evaluate the right-hand side ``repeat`` times (benchmarks: cost of one)."""
    v = np.zeros(n_sig)
    raw = np.zeros(n_sig)
    aux = np.zeros(ops.shape[0])
    dy = np.zeros(y.shape[0])
    dr = np.zeros(y.shape[0])
    acc = 0.0
    for _ in range(repeat):
        evaluate(ops, args, seq, 0, FULL, p, y, modes, relay_state, v, raw, aux, dy, dr, False)
        acc += dy[0]
    return acc


_NET = "I2 I2 I1 I2 I2"                                          # ops, args, seq, gd, relays
_STATE = "F1 F1 I1 I1 F1 I1 I1 F1 F1 I1 F1 F2 I1 I1 I1 F1"      # as integrate.STATE_FIELDS
_OUT = "F1 F2 F1 I2 F2"                                         # samples, events
"""The arrays of ``advance``'s bundles: float or int, and how many axes."""


def _bundle(arrays, lanes=0):
    """Arrays of the kinds ``arrays`` names, each with ``lanes`` leading axes more."""
    return tuple(np.zeros((1,) * (int(a[1]) + lanes), np.int64 if a[0] == "I" else np.float64)
                 for a in arrays.split())


def advance_types():
    """The argument types ``advance`` is called with: the four bundles (see above), then
    ``t_end, sample_dt, rtol, atol, max_step``."""
    from numba import typeof, types

    return (typeof(_bundle(_NET + " F1")),                               # net, with p
            typeof(DOP_TAB),                                             # tab
            typeof(_bundle(_STATE)), typeof(_bundle(_OUT))) + (types.float64,) * 5


def lanes_types():
    """The argument types ``advance_lanes`` is called with: those of ``advance`` with a
    lane axis (the parameter vectors apart, as ``P``), then the ``res`` table."""
    from numba import typeof, types

    return (typeof(_bundle(_NET)), typeof(np.zeros((1, 1))),              # net, P
            typeof(DOP_TAB),                                             # tab
            typeof(_bundle(_STATE, 1)), typeof(_bundle(_OUT, 1))) + (
        (types.float64,) * 5 + (typeof(np.zeros((1, 1), np.int64)),))


def warm_lanes():
    """Compile (or load from numba's cache) ``advance_lanes``, as :func:`warm` does
    ``advance``: apart from it, since only a sweep's workers call it."""
    advance_lanes.compile(lanes_types())


def warm(everything=True):
    """Compile (or load from numba's cache) the entry points a simulation calls, with
    the argument types :class:`~beac.engine.integrate.Simulation` passes them.

    A generated kernel (:mod:`beac.engine.codegen`) is this module with its own
    ``evaluate`` (or, in its first tier, its own functions passed to a shared
    ``advance``), and a simulation calls only its ``advance`` (a restart's mode choice,
    first step size and read-outs run here, and give the same numbers): warming it
    (``everything`` false) in a subprocess fills numba's cache, warming it again in the
    server loads that cache, and no call on a session's path compiles anything.
    """
    from numba import typeof, types

    i1 = typeof(np.zeros(1, np.int64))
    i2 = typeof(np.zeros((1, 1), np.int64))
    f1 = typeof(np.zeros(1))
    f2 = typeof(np.zeros((1, 1)))
    f = types.float64
    i = types.int64
    net = (i2, i2, i1)                              # ops, args, seq
    advance.compile(advance_types())
    if not everything:
        return
    init_modes.compile(net + (i2, i2, f1, f, f1, i1, i1, i1, f1, f1, f1, f1, f1, f1))
    initial_step.compile(net + (f1, f, f1, f1, i1, i1, f, f, f, f1, f1, f1, f1, f1))
    state_at.compile((f, f1, f1, f2, f1))
    signals.compile(net + (f1, f1, i1, i1, i))
