"""A kernel generated for one patch: the network's evaluation written out.

The interpreter in :mod:`beac.engine.kernel` runs every patch by walking its
operation table: each evaluation of the right-hand side loops over the ops,
branches on their kinds and reads their rows.  This module writes, for one
compiled :class:`~beac.engine.compile.Network`, the same evaluation as
straight-line Python (one block per op, in the network's evaluation order,
with the signal values in local variables), and compiles it with numba
together with the kernel's detection, location and resolution code (the
kernel's source, with this ``evaluate`` in place of the interpreter's, called with only
the arrays it reads).  The Runge–Kutta arithmetic of a step is written out too, for the
patch's number of states, with the Dormand–Prince coefficients as literals
(:func:`rk_source`); each of its stages is a second evaluation that computes the
derivatives only (:func:`derivatives_source`), written into the stages' loop rather than
called; the scan of every guard at the end of a step is written out guard by guard
(:func:`scan_source`), and a single guard's value, as root location probes it, is read
from a table of the guards' terms (:func:`guard_at_source`); and the array lengths the
structure fixes are constants in the code.  Each of these functions (:data:`LEAVES`)
takes, in both tiers, only the arguments it reads: numba passes every array as seven or
nine words on the stack, and those pushes had been a third of pescara's kernel time.
The kernel's functions that none of this changes (:data:`SHARED`: the firing of a
switching, the event log, the guards' values by the tables, which a restart reads) are
imported from the interpreter, compiled once for every patch.  The generated module has
the interpreter's entry points and argument lists, so
:class:`~beac.engine.integrate.Simulation` runs its ``advance`` with the same buffers,
and may change from one kernel to the other between two chunks.  A guard's cone is
evaluated as the whole network (see :func:`evaluate_source`).

What is fixed in the generated code is the patch's *structure* (the op
table's kinds, wiring, parameter slots and mode slots, the evaluation
sequence, the guard table): parameter values stay in the vector ``p``, read
at run time, so pot settings, sweeps and hardware errors change without
recompiling.  Modes, relay positions and segment indices are read at run
time too.

Every block does the interpreter's floating-point operations in the
interpreter's order (the same expressions, the same accumulation order of
the inputs), and numba compiles both without fast-math, so the two give the
same numbers bit for bit (a sum of the step's arithmetic leaves out its terms
with a zero coefficient, which changes nothing while the stages are finite;
see :func:`rk_source`); ``tests/engine/test_generated_kernel.py`` checks this
for every patch of the library.

The kernel comes in two tiers, as a tiered JIT compiles a method twice.  The patch's
own functions (:data:`LEAVES`: the evaluations, the scan, the Runge–Kutta arithmetic, a
guard's probe) are written once, into a module of their own (:func:`leaves_source`),
which both tiers import.  The first tier (:data:`QUICK`, :func:`quick_source`) wraps
each of them as a C callback; the kernel's stepping, detection, location and resolution
(:func:`shared_source`) take those callbacks as a tuple of first-class functions and
are compiled once for every patch, since numba types the tuple by the signatures alone.
A new patch's first tier is ready in 8 to 13 s, and runs 20 to 25 % slower than its
second (a call through a pointer costs about 30 ns, with each array passed as seven or
nine words, and nothing is inlined across it).  The module described above is the
second tier (:data:`FULL`, :func:`full_source`): every function of the kernel is
compiled again for the patch, because each calls the patch's functions by name.  It
calls the large ones (:data:`IMPORTED_LEAVES`) as the first tier compiled them, loaded
from numba's cache, which leaves it about half as much to compile (10 to 15 s for
pescara, where its own copies took 18 to 22 s); the small ones it compiles itself, so
that they are inlined.  All three give the same numbers bit for bit, since both tiers do
the interpreter's arithmetic.

The sources are written to a cache directory under names made of a hash of
the structure, the kernel's source and this module's version, and numba
caches their compiled code beside them: a second process (or a second session)
loads them instead of compiling them.  A cold compile takes seconds, so it runs
in a subprocess started from a background thread: a simulation runs on the
interpreter until the first tier is ready, then on the first tier until the second
is, changing over at a chunk's boundary (see :func:`request`).
"""

from __future__ import annotations

import ast
import contextlib
import fcntl
import hashlib
import importlib.util
import logging
import os
import queue
import re
import subprocess
import sys
import tempfile
import threading
import time
import types
from concurrent.futures import Future
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from . import kernel as K

if TYPE_CHECKING:
    from .compile import Network

log = logging.getLogger(__name__)

VERSION = "8"
"""Part of every cache key, with the kernel's source and this module's (a change to
either gives new keys by itself; this names the generated code's layout in its header)."""

MAX_SEQUENCE = 600
"""Longest whole-network evaluation sequence (states and ops) written out.  A larger
network runs on the interpreter: numba's compile time grows faster than the code."""

COMPILE_TIMEOUT = 600.0
"""A compile subprocess that takes longer than this is given up (the interpreter stays)."""

KERNEL_ENV = "BEAC_KERNEL"
"""``interpreter`` (the default) runs every patch on the op-table interpreter;
``generated`` compiles a kernel per patch in the background and switches to it."""
CACHE_ENV = "BEAC_KERNEL_CACHE"
"""Directory of the generated kernels and their numba caches."""

KERNEL_CHOICES = ("interpreter", "generated")

MAX_WAITING = 2
"""Compiles of new structures a process keeps waiting behind the one it runs.  Past them a
request is declined: that simulation stays on the interpreter, and a later one of the
same structure asks again (a flood of inline patches, each its own structure, would
otherwise queue twenty seconds of a core for each)."""

MAX_CACHED = 48
"""Generated kernels kept in the cache directory, each tier of a patch counted (about
2.5 MB each with numba's cache of them, and the patch's functions, which both tiers
import, about as much again).  Writing a new one removes the least recently used past
this number, so a server that compiles every patch its users send does not fill its
disk."""


def kernel_choice(choice: str | None = None) -> str:
    """The kernel a simulation asks for: ``choice``, else ``$BEAC_KERNEL``, else the
    interpreter."""
    c = choice if choice is not None else os.environ.get(KERNEL_ENV, "") or "interpreter"
    c = c.strip().lower()
    if c not in KERNEL_CHOICES:
        raise ValueError(f"kernel must be one of {', '.join(KERNEL_CHOICES)}, got {c!r} "
                         f"(from {'the argument' if choice is not None else '$' + KERNEL_ENV})")
    return c


# -- where ------------------------------------------------------------------------
def _writable(d: Path) -> bool:
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=d, prefix=".probe-"):
            pass
        return True
    except OSError:
        return False


_cache_dir: Path | None = None


def cache_dir() -> Path:
    """``$BEAC_KERNEL_CACHE`` if set; else beside the interpreter's own numba cache
    (``beac/engine/__pycache__``, writable in the image); else the user's cache
    directory; else the system's temporary directory."""
    global _cache_dir
    env = os.environ.get(CACHE_ENV)
    if env:
        d = Path(env).expanduser()
        if not _writable(d):
            raise OSError(f"${CACHE_ENV} = {env} is not a writable directory")
        return d
    if _cache_dir is not None:
        return _cache_dir
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    for d in (Path(K.__file__).resolve().parent / "__pycache__" / "generated",
              Path(xdg) / "beac" / "kernels",
              Path(tempfile.gettempdir()) / f"beac-kernels-{os.getuid()}"):
        if _writable(d):
            _cache_dir = d
            return d
    raise OSError("no writable directory for generated kernels: set $" + CACHE_ENV)


# -- what -------------------------------------------------------------------------
_KERNEL_SOURCE = Path(K.__file__).read_text(encoding="utf-8")
_SOURCES_DIGEST = hashlib.sha256(
    _KERNEL_SOURCE.encode() + b"\0" + Path(__file__).read_bytes()).digest()
_EVAL_START = "@njit(cache=True, _nrt=False)\ndef evaluate("


def structure_key(net: Network) -> str:
    """A hash of what the generated code fixes: the op table, argument table,
    evaluation sequence, guard and relay tables and the buffer sizes (no parameter
    value), with the kernel's source and this module's (the generator's) source, so a
    cached kernel written by another version of either is never loaded."""
    cached = net._kernel_key
    if cached is not None:
        return cached
    h = hashlib.sha256()
    h.update(VERSION.encode())
    h.update(_SOURCES_DIGEST)
    for a in (net.ops, net.args, net.seq, net.guards, net.relays):
        arr = np.ascontiguousarray(a, dtype=np.int64)
        h.update(repr(arr.shape).encode())
        h.update(arr.tobytes())
    h.update(repr((net.n_signals, net.n_states, net.n_modes, net.n_lamps,
                   net.n_params)).encode())
    key = h.hexdigest()[:24]
    net._kernel_key = key
    return key


QUICK = 1
"""The first tier: the patch's own functions only, run by the shared kernel through
pointers (:func:`quick_source`); compiled in about half the time of the second."""
FULL = 2
"""The second tier: every function of the kernel compiled for the patch
(:func:`full_source`), the fastest."""
_QUICK_SUFFIX = "_quick"


def module_name(net: Network, tier: int = FULL) -> str:
    return f"beac_kernel_{structure_key(net)}" + (_QUICK_SUFFIX if tier == QUICK else "")


LEAVES_PREFIX = "beac_leaves_"
"""The name of a structure's module of the patch's functions (:func:`leaves_source`),
before its structure key."""


def leaves_name(net: Network) -> str:
    return f"{LEAVES_PREFIX}{structure_key(net)}"


def tier_of(mod: types.ModuleType) -> int:
    """:data:`QUICK` or :data:`FULL`: which tier the generated module ``mod`` is."""
    return int(getattr(mod, "TIER", FULL))


def supported(net: Network) -> bool:
    """Whether this network is small enough to write out."""
    return net.ops.shape[0] + net.n_states <= MAX_SEQUENCE


def _block(lines: list[str], net: Network, entries: np.ndarray, init: bool) -> None:
    """One evaluation of ``entries`` (indices into the op table, ``-(i+1)`` for a
    state's copy), the interpreter's arithmetic in the interpreter's order."""
    ops, args = net.ops, net.args
    w = lines.append
    ind = "        "

    def store(o: int) -> None:
        """Signal ``o``'s value (local ``s{o}``) as both its output and its raw value."""
        w(f"{ind}v[{o}] = s{o}")
        w(f"{ind}raw[{o}] = s{o}")

    for q in entries.tolist():
        if q < 0:
            i = -q - 1
            o = int(ops[i, K.C_OUT])
            st = int(ops[i, K.C_STATE])
            w(f"{ind}s{o} = y[{st}]")
            store(o)
            continue
        i = q
        row = [int(x) for x in ops[i]]
        k = row[K.C_KIND]
        pb = row[K.C_PAR]
        o = row[K.C_OUT]

        def acc(row: list[int] = row) -> None:
            w(f"{ind}acc = 0.0")
            for a in range(row[K.C_A0], row[K.C_A1]):
                w(f"{ind}acc += p[{int(args[a, 1])}] * s{int(args[a, 0])}")

        w(f"{ind}# op {i}")
        if k == K.OP_INT:
            st = row[K.C_STATE]
            m = row[K.C_MODE]
            rr = row[K.C_X1]
            acc()
            w(f"{ind}d = -acc + p[{pb + K.INT_DRIFT}]")
            w(f"{ind}draw[{st}] = d")
            held = f"relay_state[{rr}] == {row[K.C_X2]}" if rr >= 0 else "False"
            w(f"{ind}held = {held}")
            if init:
                w(f"{ind}if init and not held:")
                w(f"{ind}    ys = y[{st}]")
                w(f"{ind}    if ys >= p[{pb + K.INT_HI}] and d > 0.0:")
                w(f"{ind}        modes[{m}] = 1")
                w(f"{ind}    elif ys <= p[{pb + K.INT_LO}] and d < 0.0:")
                w(f"{ind}        modes[{m}] = -1")
                w(f"{ind}    else:")
                w(f"{ind}        modes[{m}] = 0")
            w(f"{ind}if held or modes[{m}] != 0:")
            w(f"{ind}    dy[{st}] = 0.0")
            w(f"{ind}else:")
            w(f"{ind}    dy[{st}] = d")
            continue
        if k == K.OP_REF:
            w(f"{ind}s{o} = p[{pb + K.REF_VOLTS}]")
            store(o)
            continue
        if k == K.OP_POT:
            w(f"{ind}s{o} = p[{pb + K.POT_SETTING}] * s{row[K.C_X1]}")
            store(o)
            continue
        if k == K.OP_SW:
            w(f"{ind}if relay_state[{row[K.C_X1]}] == 1:")
            w(f"{ind}    s{o} = s{row[K.C_X2]}")
            w(f"{ind}else:")
            w(f"{ind}    s{o} = s{row[K.C_X3]}")
            store(o)
            continue
        if k == K.OP_SUM:
            acc()
            w(f"{ind}r = -acc + p[{pb + K.SUM_OFFSET}]")
            lo, hi = f"p[{pb + K.SUM_LO}]", f"p[{pb + K.SUM_HI}]"
        elif k == K.OP_HG:
            slot = row[K.C_X1]
            acc()
            w(f"{ind}aux[{i}] = acc")
            if init:
                w(f"{ind}if init:")
                w(f"{ind}    if acc > 0.0:")
                w(f"{ind}        modes[{slot}] = 1")
                w(f"{ind}    elif acc < 0.0:")
                w(f"{ind}        modes[{slot}] = -1")
            w(f"{ind}if modes[{slot}] > 0:")
            w(f"{ind}    r = -p[{pb + K.HG_LINEAR}] * acc - p[{pb + K.HG_A}]"
              f" + p[{pb + K.HG_OFFSET}]")
            w(f"{ind}else:")
            w(f"{ind}    r = -p[{pb + K.HG_LINEAR}] * acc + p[{pb + K.HG_B}]"
              f" + p[{pb + K.HG_OFFSET}]")
            lo, hi = f"p[{pb + K.HG_LO}]", f"p[{pb + K.HG_HI}]"
        elif k == K.OP_MUL:
            qs = row[K.C_X3]
            w(f"{ind}xv = s{row[K.C_X1]}")
            w(f"{ind}yv = s{row[K.C_X2]}")
            w(f"{ind}g = 1.0")
            if qs >= 0:
                if init:
                    w(f"{ind}if init:")
                    w(f"{ind}    qd = 0")
                    w(f"{ind}    if xv < 0.0:")
                    w(f"{ind}        qd += 1")
                    w(f"{ind}    if yv < 0.0:")
                    w(f"{ind}        qd += 2")
                    w(f"{ind}    modes[{qs}] = qd")
                w(f"{ind}g = 1.0 + p[{pb + K.MUL_GAIN} + modes[{qs}]]")
            w(f"{ind}r = p[{pb + K.MUL_COEF}] * xv * yv * g + p[{pb + K.MUL_OFFSET}]")
            lo, hi = f"p[{pb + K.MUL_LO}]", f"p[{pb + K.MUL_HI}]"
        elif k == K.OP_DIV:
            acc()
            w(f"{ind}den = s{row[K.C_X1]}")
            w(f"{ind}aux[{i}] = den")
            w(f"{ind}if den != 0.0:")
            w(f"{ind}    r = -p[{pb + K.DIV_SCALE}] * acc / den + p[{pb + K.DIV_OFFSET}]")
            w(f"{ind}else:")
            w(f"{ind}    r = p[{pb + K.DIV_HI}] if acc >= 0.0 else p[{pb + K.DIV_LO}]")
            lo, hi = f"p[{pb + K.DIV_LO}]", f"p[{pb + K.DIV_HI}]"
        elif k == K.OP_FG:
            npt = row[K.C_X2]
            slot = row[K.C_X3]
            xs0 = pb + K.FG_POINTS
            ys0 = pb + K.FG_POINTS + npt
            w(f"{ind}xin = s{row[K.C_X1]}")
            if init:
                w(f"{ind}if init:")
                w(f"{ind}    seg = 0")
                w(f"{ind}    while seg < {npt - 2} and xin > p[{xs0 + 1} + seg]:")
                w(f"{ind}        seg += 1")
                w(f"{ind}    modes[{slot}] = seg")
            w(f"{ind}seg = modes[{slot}]")
            w(f"{ind}x0 = p[{xs0} + seg]")
            w(f"{ind}x1 = p[{xs0 + 1} + seg]")
            w(f"{ind}y0 = p[{ys0} + seg]")
            w(f"{ind}y1 = p[{ys0 + 1} + seg]")
            w(f"{ind}r = y0 + (y1 - y0) * (xin - x0) / (x1 - x0)")
            lo, hi = f"p[{pb + K.FG_LO}]", f"p[{pb + K.FG_HI}]"
        else:  # pragma: no cover
            raise AssertionError(f"op kind {k}")
        m = row[K.C_MODE]
        w(f"{ind}raw[{o}] = r")
        if init:
            w(f"{ind}if init:")
            w(f"{ind}    if r > {hi}:")
            w(f"{ind}        modes[{m}] = 1")
            w(f"{ind}    elif r < {lo}:")
            w(f"{ind}        modes[{m}] = -1")
            w(f"{ind}    else:")
            w(f"{ind}        modes[{m}] = 0")
        w(f"{ind}mm = modes[{m}]")
        w(f"{ind}if mm == 1:")
        w(f"{ind}    s{o} = {hi}")
        w(f"{ind}elif mm == -1:")
        w(f"{ind}    s{o} = {lo}")
        w(f"{ind}else:")
        w(f"{ind}    s{o} = r")
        w(f"{ind}v[{o}] = s{o}")


def evaluate_source(net: Network) -> str:
    """The generated ``evaluate``: the interpreter's arguments less the op table, its
    argument table, the sequence and the range of it (the kernel's calls are rewritten
    to match, see :data:`_CALL`).

    Only the whole network is written out, without its ``init`` branches: a
    restart chooses its modes with the interpreter's own evaluation (the kernel's
    ``evaluate_init``, renamed ``_interpreted`` here, and called by ``init_modes``
    only), and a guard's cone is evaluated as the whole network.  The
    values a guard reads are the same either way (each op's value depends on its
    inputs only), and nothing reads the other signals before the next full
    evaluation; writing out the cones and the ``init`` branches as well made the
    code four times longer, and numba's compile time grows faster than that.
    """
    n_full = net.ops.shape[0] + net.n_states
    lines = [
        "@njit(cache=True, _nrt=False)",
        "def evaluate(p, y, modes, relay_state, v, raw, aux, dy, draw, init):",
        '    """The network of one patch, written out (see beac.engine.codegen)."""',
        "    s0 = 0.0",
        "    v[0] = 0.0",
        "    raw[0] = 0.0",
        "    if True:",
    ]
    _block(lines, net, net.seq[:n_full], False)
    return "\n".join(lines)


_SIGNAL_STORE = re.compile(r"^\s*(v|raw|aux|draw)\[\d+\] = [^\n]*$")


def derivatives_source(net: Network) -> str:
    """``evaluate_dy``: the generated ``evaluate`` that writes the derivatives only.

    The Runge–Kutta stages read nothing else, and they are three quarters of all
    evaluations.  Without the stores of every signal's output and raw value the signals
    stay in registers, and those that feed no integrator are not computed at all.  Each
    derivative is the same expression of the same values as in ``evaluate``.  (The
    signal buffers keep the values of the last full evaluation, which nothing reads
    before the next one: in the interpreter they hold a stage's values there.)
    """
    full = evaluate_source(net).split("\n")
    body = full[full.index("    if True:") + 1:]
    kept = [ln for ln in body if not _SIGNAL_STORE.match(ln)]
    return "\n".join([
        "@njit(cache=True, _nrt=False)",
        "def evaluate_dy(p, y, modes, relay_state, dy):",
        '    """The derivatives of one patch, written out (see beac.engine.codegen)."""',
        "    s0 = 0.0",
        "    if True:",
        *kept])


def scan_source(net: Network) -> str:
    """``scan``: every guard's value and expected sign, written out guard by guard.

    The interpreter's :func:`~beac.engine.kernel.guards` reads each guard's kind and its
    operands' indices from the guard and op tables and branches on the kind; here each
    guard is two assignments, its kind chosen and its indices written in.  Each active
    guard's value is the interpreter's expression of the same operands, so the two give
    the same numbers bit for bit.  The end of every step and every round of a
    switching's cascade scan all the guards, and the tables' lookups were most of a
    scan's cost.  (A single guard, as root location probes it: :func:`guard_at_source`.)

    There is no branch: an inactive guard is given the sign 0, and its value is what it
    would be if active.  The interpreter gives an inactive guard the value 0, but an
    overload lamp's guard its value, as here: a lamp that goes out inside a step makes
    its other guard active, whose crossing is located from the value the step began with
    (with 0 there, the two kernels' event times differed by up to 7e-15 s).  Any other
    guard becomes active only by a switching, after which the step begins again.
    Numba's compile time grows with the number of blocks: with a branch per
    guard, the scan of pescara's 115 guards took 4.1 s to compile instead of 2.9 s.
    """
    lines = [
        "@njit(cache=True, _nrt=False)",
        "def scan(p, y, v, raw, aux, draw, modes, relay_state, lamp_on, gval, gexp):",
        '    """Every guard of one patch, written out (see beac.engine.codegen)."""',
    ]
    w = lines.append
    for j, t in enumerate(_guard_terms(net)):
        w(f"    gval[{j}] = {t.value}")
        sign = t.sign if t.sign.lstrip("-").isdigit() else f"({t.sign})"
        w(f"    gexp[{j}] = {t.sign}" if t.active is None else
          f"    gexp[{j}] = {sign} * ({t.active})")
    if net.guards.shape[0] == 0:
        w("    pass")
    return "\n".join(lines[:3] + _read_once(lines[3:]))


class _Term(NamedTuple):
    """A guard's value ``array[index] [* modes[times]] - minus`` (``minus``: a slot of
    ``p``, that slot plus a mode, or a constant), its expected sign and (None: always)
    when it is active, as expressions of what an evaluation fills."""

    array: str                  # y, raw, aux, draw or v
    index: int
    times: int | None           # a mode's slot
    minus_p: int | None         # a slot of p ...
    minus_p_mode: int | None    # ... plus this mode's value
    minus: float                # or a constant
    sign: str
    active: str | None

    @property
    def value(self) -> str:
        val = f"{self.array}[{self.index}]"
        if self.times is not None:
            val += f" * modes[{self.times}]"
        if self.minus_p is not None:
            plus = f" + modes[{self.minus_p_mode}]" if self.minus_p_mode is not None else ""
            return f"{val} - p[{self.minus_p}{plus}]"
        if self.minus:
            return f"{val} - {self.minus!r}" if self.minus > 0 else f"{val} + {-self.minus!r}"
        return val


def _guard_terms(net: Network) -> list[_Term]:
    """Each guard as the interpreter's :func:`~beac.engine.kernel.guards` computes it,
    case by case."""
    gd, ops = net.guards, net.ops
    terms: list[_Term] = []

    def guard(array: str, index: int, sign: str, active: str | None = None, *,
              times: int | None = None, minus_p: int | None = None,
              minus_p_mode: int | None = None, minus: float = 0.0) -> None:
        terms.append(_Term(array, index, times, minus_p, minus_p_mode, minus, sign, active))

    for j in range(gd.shape[0]):
        kind, i, f2, f3 = (int(x) for x in gd[j, :4])
        row = [int(x) for x in ops[i]]
        out, pb = row[K.C_OUT], row[K.C_PAR]
        m = row[K.C_MODE]
        mode = f"modes[{m}]"
        if kind == K.G_AMP_HI:          # 1 if m == 1 else -1
            guard("raw", out, f"2 * ({mode} == 1) - 1", minus_p=pb + f2)
        elif kind == K.G_AMP_LO:        # -1 if m == -1 else 1
            guard("raw", out, f"1 - 2 * ({mode} == -1)", minus_p=pb + f2)
        elif kind in (K.G_LAMP_HI, K.G_LAMP_LO):
            ls = f"lamp_on[{row[K.C_LAMP]}]"
            if kind == K.G_LAMP_HI:     # while not below: 1 if above else -1
                guard("raw", out, f"2 * ({ls} == {K.LAMP_ABOVE}) - 1", f"{ls} != {K.LAMP_BELOW}",
                      minus=K.LINEAR)
            else:                       # while not above: -1 if below else 1
                guard("raw", out, f"1 - 2 * ({ls} == {K.LAMP_BELOW})", f"{ls} != {K.LAMP_ABOVE}",
                      minus=-K.LINEAR)
        elif kind in (K.G_INT_HI, K.G_INT_LO, K.G_INT_REL):
            rr, st = row[K.C_X1], row[K.C_STATE]
            free = f"(relay_state[{rr}] != {row[K.C_X2]}) & " if rr >= 0 else ""
            if kind == K.G_INT_REL:     # while free and limited
                guard("draw", st, "1", f"{free}({mode} != 0)", times=m)
            elif kind == K.G_INT_HI:    # while free and inside
                guard("y", st, "-1", f"{free}({mode} == 0)", minus_p=pb + K.INT_HI)
            else:
                guard("y", st, "1", f"{free}({mode} == 0)", minus_p=pb + K.INT_LO)
        elif kind == K.G_CMP:
            guard("aux", i, f"modes[{row[K.C_X1]}]")
        elif kind in (K.G_QX, K.G_QY):  # while the quadrant gains differ
            g = pb + K.MUL_GAIN
            differ = " | ".join(f"(p[{g + k}] != p[{g}])" for k in (1, 2, 3))
            bit, src = (1, row[K.C_X1]) if kind == K.G_QX else (2, row[K.C_X2])
            guard("v", src, f"1 - 2 * ((modes[{row[K.C_X3]}] & {bit}) != 0)", differ)
        elif kind in (K.G_FG_LO, K.G_FG_HI):
            seg = f"modes[{row[K.C_X3]}]"
            xs0 = pb + K.FG_POINTS
            if kind == K.G_FG_LO:       # above the first segment
                guard("v", row[K.C_X1], "1", f"{seg} > 0", minus_p=xs0,
                      minus_p_mode=row[K.C_X3])
            else:                       # below the last
                guard("v", row[K.C_X1], "-1", f"{seg} < {row[K.C_X2] - 2}", minus_p=xs0 + 1,
                      minus_p_mode=row[K.C_X3])
        elif kind == K.G_DIV:
            guard("aux", i, "-1")
        elif kind == K.G_WATCH:
            guard("v", f2, f"modes[{f3}]")
        else:  # pragma: no cover
            raise AssertionError(f"guard kind {kind}")
    return terms


_ARRAYS = ("y", "raw", "aux", "draw", "v")
"""The arrays a guard reads its operand from, by their codes in :func:`guard_at_source`."""


def guard_at_source(net: Network) -> str:
    """``_guard_at``: one guard's value inside the dense segment, as root location probes
    it (about five probes a crossing, seventy in a cycle of pescara).

    The interpreter's ``_guard_at`` calls three functions: the interpolation, the
    evaluation of the guard's cone and :func:`~beac.engine.kernel.guards` for the one
    guard, which reads its kind and operands from the tables.  Each numba call passes
    every array as seven or nine words, and those calls cost more than their work.  Here
    the whole network is evaluated (the generated ``evaluate``, as for the scan) and the
    guard's value is read from a table of its terms (:class:`_Term`) written into the
    module, with no call for the guard: the interpreter's expression of the same
    operands, so the same numbers bit for bit (an active guard's: location probes no
    other).  Pescara's probe
    took 90 to 118 ns and takes about 50, and the table adds no compile time to speak of.
    A guard on a state (a limited integrator's limits; a fifth of pescara's probes) needs
    neither the evaluation nor the other states: its probe interpolates that state alone,
    with :func:`~beac.engine.kernel.interp`'s arithmetic, so the same bits.
    (The network written out once more, into locals, with a branch per guard returning
    its value, made the probe only a little faster, and cost 2.8 s more of compile.)
    """
    terms = _guard_terms(net)
    table = [[_ARRAYS.index(t.array), t.index, -1 if t.times is None else t.times,
              -1 if t.minus_p is None else t.minus_p,
              -1 if t.minus_p_mode is None else t.minus_p_mode] for t in terms] or [[0] * 5]
    consts = [t.minus for t in terms] or [0.0]
    return "\n".join([
        f"_GUARD_TERMS = np.array({table!r}, np.int64)",
        f"_GUARD_MINUS = np.array({consts!r})",
        "",
        "",
        "@njit(cache=True, _nrt=False)",
        "def _guard_at(tq, j, gd, ops, args, seq, p, t0, h, y0, F, modes, relay_state, lamp_on, "
        "yq, v,",
        "              raw, aux, dyt, dr, gv, ge):",
        '    """Guard ``j``\'s value at ``tq`` on the dense segment (see beac.engine.codegen)."""',
        "    a = _GUARD_TERMS[j, 0]",
        "    i = _GUARD_TERMS[j, 1]",
        "    if a == 0:",
        "        # a state: its interpolant alone (interp's arithmetic for one component)",
        "        x = (tq - t0) / h",
        "        acc = F[6, i]",
        "        acc = F[5, i] + acc * x",
        "        acc = F[4, i] + acc * (1.0 - x)",
        "        acc = F[3, i] + acc * x",
        "        acc = F[2, i] + acc * (1.0 - x)",
        "        acc = F[1, i] + acc * x",
        "        acc = F[0, i] + acc * (1.0 - x)",
        "        val = y0[i] + acc * x",
        "    else:",
        "        interp(tq, t0, h, y0, F, yq)",
        "        evaluate(p, yq, modes, relay_state, v, raw, aux, dyt, dr, False)",
        "        if a == 1:",
        "            val = raw[i]",
        "        elif a == 2:",
        "            val = aux[i]",
        "        elif a == 3:",
        "            val = dr[i]",
        "        else:",
        "            val = v[i]",
        "    m = _GUARD_TERMS[j, 2]",
        "    if m >= 0:",
        "        val = val * modes[m]",
        "    k = _GUARD_TERMS[j, 3]",
        "    if k >= 0:",
        "        mk = _GUARD_TERMS[j, 4]",
        "        return val - p[k + modes[mk]] if mk >= 0 else val - p[k]",
        "    return val - _GUARD_MINUS[j]",
    ])


_READ = re.compile(r"\b(modes|relay_state|lamp_on|p|raw|y|draw|v|aux)\[(\d+)\]")


def _read_once(body: list[str]) -> list[str]:
    """``body`` (assignments to ``gval`` and ``gexp``, which read no array they write) with
    each array element it reads at a constant index read once, into a local, first.

    The values are the same, so the numbers are too; numba lowers a local's use in a
    fraction of the time it takes to lower an array's element (pescara's scan reads 371
    elements, 165 of them distinct: its share of the cold compile went from 2.8 s to
    2.0 s)."""
    names: dict[str, str] = {}

    def local(m: re.Match[str]) -> str:
        return names.setdefault(m.group(0), f"{m.group(1)}_{m.group(2)}")

    out = []
    for line in body:
        lhs, eq, rhs = line.partition(" = ")
        out.append(lhs + eq + _READ.sub(local, rhs) if eq else line)
    return [f"    {name} = {element}" for element, name in names.items()] + out


def _coef(c: float) -> str:
    return repr(float(c))


def _terms(coefs: np.ndarray, rows: range, keep_from: int) -> str:
    """``c0 * K[j0, i] + c1 * K[j1, i] + ...`` over ``rows``, in order, without the terms
    whose coefficient is zero, except on the rows from ``keep_from`` on: those may not be
    finite, and ``0.0 * inf`` must stay a NaN there as in the interpreter's loop."""
    out = [f"{_coef(coefs[j])} * K[{j}, i]" for j in rows
           if coefs[j] != 0.0 or j >= keep_from]
    return " + ".join(out) if out else "0.0"


def rk_source(n: int, derivatives: str | None = None) -> str:
    """The Runge–Kutta arithmetic of the kernel (``_stages``, ``_combine``, ``_error``,
    ``_dense``) for ``n`` states, with the Dormand–Prince coefficients written in.

    With ``derivatives`` (a :func:`derivatives_source`), each stage's evaluation is
    written into ``_stages`` instead of called: a call passes each of its five arrays as
    seven words, and pushing those was almost half of ``_stages``'s time (eleven calls a
    step).  The expressions are the same, so the numbers are too.

    The interpreter's loops run over the tableau's arrays and the state vector's length;
    here the coefficients are literals, the terms with a zero coefficient are left out
    and ``n`` is a constant, so the compiler unrolls the sums.  The remaining terms are
    added in the interpreter's order, so every finite stage gives the interpreter's
    numbers bit for bit.  A term with a zero coefficient changes a sum only when its
    stage is not finite (``0.0 * inf`` is NaN): the step's end keeps every term, so such
    a step is rejected here exactly as there; the error estimate and the interpolant read
    stages that an accepted step has shown to be finite, except the interpolant's own
    three, whose terms are all kept.
    """
    A, B, E3, E5, D = K.DOP_A, K.DOP_B, K.DOP_E3, K.DOP_E5, K.DOP_D
    ns, ne = K.N_STAGES, K.N_STAGES_EXT
    lines = [
        "@njit(cache=True, _nrt=False)",
        "def _stages(s0, s1, y0, h, A, K, ytmp, ops, args, seq, p, modes, relay_state, v, "
        "raw, aux, dyt, dr):",
        # (the kernel's one call of it: stages 1 to 11, a step's; the bounds, dropped from
        # the calls, would be numba's literals there and a plain integer in a C callback,
        # and numba compiles a function once for each)
        '    """A step\'s Runge–Kutta stages 1 .. 11, written out (see beac.engine.codegen)."""',
        f"    for s in range(1, {ns}):",
    ]
    def stage(s: int, ind: str, y: str) -> list[str]:
        return [f"{ind}for i in range({n}):",
                f"{ind}    {y}[i] = y0[i] + h * ({_terms(A[s], range(s), ns + 1)})"]

    for s in range(1, ns):      # stage 12 is the step's end, evaluated by _try_step
        lines += [f"        {'if' if s == 1 else 'elif'} s == {s}:", *stage(s, " " * 12, "ytmp")]
    lines += [
        *(_inlined(derivatives, "ytmp", "dyt", "        ") if derivatives else
          ["        evaluate_dy(p, ytmp, modes, relay_state, dyt)"]),
        f"        for i in range({n}):",
        "            K[s, i] = dyt[i]",
        "", "",
        "@njit(cache=True, _nrt=False)",
        "def _combine(y0, h, B, K, ynew):",
        "    finite = True",
        f"    for i in range({n}):",
        f"        ynew[i] = y0[i] + h * ({_terms(B, range(ns), 0)})",
        "        if not np.isfinite(ynew[i]):",
        "            finite = False",
        "    return finite",
        "", "",
        "@njit(cache=True, _nrt=False)",
        "def _error(y0, ynew, K, E3, E5, rtol, atol):",
        "    e5 = 0.0",
        "    e3 = 0.0",
        f"    for i in range({n}):",
        "        sc = atol + max(abs(y0[i]), abs(ynew[i])) * rtol",
        # row 12 (the derivatives at the step's end) is finite only if the error is
        f"        a5 = {_terms(E5, range(ns + 1), ns)}",
        f"        a3 = {_terms(E3, range(ns + 1), ns)}",
        "        e5 += (a5 / sc) ** 2",
        "        e3 += (a3 / sc) ** 2",
        "    return e5, e3",
        "", "",
        "@njit(cache=True, _nrt=False)",
        "def _dense(ops, args, seq, p, modes, relay_state, t0, h, y0, y1, f0, f1, K, F, v, "
        "raw, aux, dyt, dr, A, C, D, yt):",
        # the interpolant's three stages, written here: numba compiles a function once for
        # each set of constant arguments, so calling _stages here compiled a second copy
        *[ln for s in range(ns + 1, ne) for ln in [
            *stage(s, "    ", "yt"),
            "    evaluate_dy(p, yt, modes, relay_state, dyt)",
            f"    for i in range({n}):",
            f"        K[{s}, i] = dyt[i]"]],
        f"    for i in range({n}):",
        "        dyv = y1[i] - y0[i]",
        "        F[0, i] = dyv",
        "        F[1, i] = h * f0[i] - dyv",
        "        F[2, i] = 2.0 * dyv - h * (f1[i] + f0[i])",
    ]
    for r in range(D.shape[0]):
        lines.append(f"        F[{3 + r}, i] = h * ({_terms(D[r], range(ne), ns + 1)})")
    return "\n".join(lines)


_CALL = re.compile(r"\bevaluate\(ops, args, seq, (?:0, FULL|gd\[j, G_C0\], gd\[j, G_C1\]),"
                   r"\s*")
"""A call of the interpreter's ``evaluate`` in the kernel's source; the generated one takes
only the arrays it reads (a numba call passes each array as seven or nine words, and the
op table, its arguments and the sequence made a quarter of every evaluation's call)."""

_SIG_TYPES = {"F1": "float64[::1]", "F2": "float64[:, ::1]", "I1": "int64[::1]",
              "I2": "int64[:, ::1]", "f8": "float64", "i8": "int64", "b1": "boolean"}


class Leaf(NamedTuple):
    """A function written out for each patch that the shared kernel calls."""

    name: str
    returns: str
    params: str
    """Its parameters as ``name:type``, in the order the kernel passes them; a ``-``
    before one the generated function never reads (nor may read): it is defined, and
    called, without it, since every argument a call passes costs time (through a pointer
    or not: numba passes each array as seven or nine words)."""

    def parameters(self) -> list[tuple[str, str, bool]]:
        """``(name, type, passed)`` of each parameter."""
        return [(p.lstrip("-").split(":")[0], p.split(":")[1], not p.startswith("-"))
                for p in self.params.split()]

    def signature(self) -> str:
        kept = [_SIG_TYPES[t] for _, t, passed in self.parameters() if passed]
        return f"{_SIG_TYPES.get(self.returns, self.returns)}({', '.join(kept)})"


LEAVES: tuple[Leaf, ...] = (
    Leaf("evaluate", "void", "p:F1 y:F1 modes:I1 relay_state:I1 v:F1 raw:F1 aux:F1 dy:F1 "
                             "draw:F1 -init:b1"),
    Leaf("scan", "void", "p:F1 y:F1 v:F1 raw:F1 aux:F1 draw:F1 modes:I1 relay_state:I1 "
                         "lamp_on:I1 gval:F1 gexp:I1"),
    Leaf("_stages", "void", "-s0:i8 -s1:i8 y0:F1 h:f8 -A:F2 K:F2 ytmp:F1 -ops:I2 -args:I2 -seq:I1 "
                            "p:F1 modes:I1 relay_state:I1 -v:F1 -raw:F1 -aux:F1 dyt:F1 -dr:F1"),
    Leaf("_combine", "b1", "y0:F1 h:f8 -B:F1 K:F2 ynew:F1"),
    Leaf("_error", "UniTuple(float64, 2)", "y0:F1 ynew:F1 K:F2 -E3:F1 -E5:F1 rtol:f8 atol:f8"),
    Leaf("_dense", "void", "-ops:I2 -args:I2 -seq:I1 p:F1 modes:I1 relay_state:I1 -t0:f8 h:f8 "
                           "y0:F1 y1:F1 f0:F1 f1:F1 K:F2 F:F2 -v:F1 -raw:F1 -aux:F1 dyt:F1 "
                           "-dr:F1 -A:F2 -C:F1 -D:F2 yt:F1"),
    Leaf("_guard_at", "f8", "tq:f8 j:i8 -gd:I2 -ops:I2 -args:I2 -seq:I1 p:F1 t0:f8 h:f8 y0:F1 "
                            "F:F2 modes:I1 relay_state:I1 -lamp_on:I1 yq:F1 v:F1 raw:F1 aux:F1 "
                            "dyt:F1 dr:F1 -gv:F1 -ge:I1"),
)
"""The functions written out for each patch that the kernel's step, detection, location
and resolution call, in the order of the tuple ``fx`` they are passed in.  Each is
defined with, and called with, only the parameters it reads; the first tier compiles
each as a C callback (``cfunc``), so the shared code (:func:`shared_source`), which calls
them through ``fx``, is typed by their signatures alone and compiled once for every
patch."""

IMPORTED_LEAVES = ("evaluate", "evaluate_dy", "scan", "_stages", "_dense")
"""The patch's functions the second tier imports from the module of the patch's
functions (:func:`leaves_source`), as the first tier compiled them: the large ones, most
of a cold compile of the second tier (7.6 of pescara's 18.6 s, measured once), and too
large to be inlined where they are called.  The others (``_combine``, ``_error``, ``_guard_at``) it
writes into its own code, where they are inlined; loaded from the cache, they could not
be."""


def _drop_unread(text: str) -> str:
    """``text`` (a function of the shared kernel) with each call ``fx[k](...)`` passing
    only the parameters :data:`LEAVES` marks as read."""
    calls = [node for node in ast.walk(ast.parse(text))
             if isinstance(node, ast.Call) and isinstance(node.func, ast.Subscript)
             and isinstance(node.func.value, ast.Name) and node.func.value.id == "fx"]
    return _rewrite_calls(text, calls, lambda node: LEAVES[node.func.slice.value].parameters(),
                          lambda node: f"fx[{node.func.slice.value}]")


def _leaf_calls_unread_dropped(src: str) -> str:
    """``src`` (generated functions) with every leaf of :data:`LEAVES` it defines taking,
    and every call of a leaf passing, only the parameters the leaf reads.

    Numba passes every array argument as seven or nine words on the stack, and in
    pescara's kernel those pushes were a third of its time; the first tier's calls through
    pointers drop the same arguments (:func:`_drop_unread`).  A leaf that reads a
    parameter it would drop is refused here (it would read a global of that name, or
    fail to compile)."""
    leaves = {leaf.name: leaf.parameters() for leaf in LEAVES}
    tree = ast.parse(src)
    for fn in tree.body:
        if not isinstance(fn, ast.FunctionDef) or fn.name not in leaves:
            continue
        params = leaves[fn.name]
        assert [a.arg for a in fn.args.args] == [n for n, _, _ in params], \
            f"{fn.name}'s parameters are not LEAVES'"
        read = {n.id for n in ast.walk(fn) if isinstance(n, ast.Name)}
        unread = {n for n, _, passed in params if not passed}
        assert not read & unread, f"{fn.name} reads {sorted(read & unread)}"
        m = re.search(rf"^def {fn.name}\(([^)]*)\):", src, flags=re.M)
        assert m, f"no {fn.name} in the module"
        kept = ", ".join(n for n, _, passed in params if passed)
        src = src[:m.start()] + f"def {fn.name}({kept}):" + src[m.end():]
    calls = [node for node in ast.walk(ast.parse(src))
             if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
             and node.func.id in leaves]
    return _rewrite_calls(src, calls, lambda node: leaves[node.func.id],
                          lambda node: node.func.id)


def _rewrite_calls(src: str, calls: list[ast.Call], params_of, callee_of) -> str:
    """``src`` with each of ``calls`` passing only the arguments whose parameter (in
    ``params_of(call)``, as :meth:`Leaf.parameters`) is read, and calling
    ``callee_of(call)``."""
    starts = [0]
    for ln in src.split("\n"):
        starts.append(starts[-1] + len(ln.encode()) + 1)
    raw = src.encode()

    def at(line: int, col: int) -> int:
        return starts[line - 1] + col

    for node in sorted(calls, key=lambda c: (c.lineno, c.col_offset), reverse=True):
        params = params_of(node)
        assert len(node.args) == len(params), f"{callee_of(node)} called with {len(node.args)}"
        kept = [raw[at(a.lineno, a.col_offset):at(a.end_lineno, a.end_col_offset)].decode()
                for a, (_, _, passed) in zip(node.args, params, strict=True) if passed]
        call = f"{callee_of(node)}({', '.join(kept)})"
        raw = (raw[:at(node.lineno, node.col_offset)] + call.encode()
               + raw[at(node.end_lineno, node.end_col_offset):])
    return raw.decode()


def _kernel_source() -> str:
    """The kernel's source with its calls of ``evaluate`` and ``scan`` rewritten to the
    generated functions' argument lists, and its own ``evaluate`` renamed
    ``_interpreted``."""
    src = _CALL.sub("evaluate(", _KERNEL_SOURCE.replace(_EVAL_START,
                                                        _EVAL_START[:-9] + "_interpreted(", 1))
    src = src.replace("scan(gd, ops, ", "scan(")
    assert "evaluate(ops" not in src, "a call of evaluate the generator does not know"
    return src


def _functions(src: str) -> dict[str, tuple[int, int, set[str]]]:
    """The module-level functions of ``src``: their first line (the decorator's) and last
    line (0-based, exclusive) and the names they call."""
    tree = ast.parse(src)
    out = {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            first = min([d.lineno for d in node.decorator_list] + [node.lineno]) - 1
            calls = {c.func.id for c in ast.walk(node)
                     if isinstance(c, ast.Call) and isinstance(c.func, ast.Name)}
            out[node.name] = (first, node.end_lineno, calls)
    return out


def _head(src: str) -> str:
    """The kernel's source before its first function: its imports and constants."""
    return src[:src.index("\n@njit")]


def shared_source() -> str:
    """The kernel's stepping, detection, location and resolution, with the functions
    written out per patch (:data:`LEAVES`) taken as arguments: ``advance`` and every
    function of the kernel it reaches that calls one of them, each with a first
    argument ``fx`` (the tuple of the patch's functions), which it passes on; a call of
    a leaf ``f`` becomes ``fx[k](...)``.  The kernel's functions these call that reach no
    leaf are imported from the interpreter (compiled into its cache once).

    This source is the same for every patch, and numba types a tuple of C callbacks by
    their signatures, so this module is compiled once per version of the kernel and
    generator, and a new patch compiles only its own functions."""
    src = _kernel_source()
    lines = src.split("\n")
    funcs = _functions(src)
    leaves = [leaf.name for leaf in LEAVES]
    reach: set[str] = set()
    todo = ["advance"]
    while todo:
        f = todo.pop()
        if f in reach or f in leaves or f not in funcs:
            continue
        reach.add(f)
        todo += funcs[f][2] & funcs.keys()

    def calls_leaf(f: str, seen: set[str]) -> bool:
        # (a leaf's name is not always defined in this source: evaluate is renamed)
        seen.add(f)
        callees = funcs[f][2]
        return bool(callees & set(leaves)) or any(
            calls_leaf(g, seen) for g in (callees & funcs.keys()) - seen - set(leaves))

    generic = {f for f in reach if calls_leaf(f, set())}
    free = sorted(reach - generic)
    out = [f"# Generated by beac.engine.codegen (version {VERSION}): the kernel's code shared by",
           "# every generated kernel; rebuilt from the kernel's source, never edited.",
           _head(src),
           f"from beac.engine.kernel import {', '.join(free)}  # noqa: E402, F401",
           "", ""]
    for f in sorted(generic, key=lambda g: funcs[g][0]):
        a, b, _ = funcs[f]
        text = "\n".join(lines[a:b]).replace(f"def {f}(", "def \0(", 1)
        for k, leaf in enumerate(leaves):
            text = re.sub(rf"(?<![\w.\0]){leaf}\(", f"fx[{k}](", text)
        for g in generic:
            text = re.sub(rf"(?<![\w.\0]){g}\(", f"{g}(fx, ", text)
        out += [_drop_unread(text.replace("def \0(", f"def {f}(fx, ", 1)), "", ""]
    return "\n".join(out).rstrip() + "\n"


def _wrapper(leaf: Leaf) -> str:
    """The C callback of the generated function ``leaf``: the parameters it reads."""
    kept = ", ".join(p for p, _, passed in leaf.parameters() if passed)
    return "\n".join([f"@cfunc({leaf.signature()!r}, cache=True, _nrt=False)",
                      f"def {_c_name(leaf.name)}({kept}):",
                      f"    return {leaf.name}({kept})"])


def _c_name(name: str) -> str:
    return f"_c{name if name.startswith('_') else '_' + name}"


def _inlined(derivatives: str, y: str, dy: str, indent: str) -> list[str]:
    """The body of ``evaluate_dy`` (``derivatives``) as lines to write in place of a call
    ``evaluate_dy(p, y, modes, relay_state, dy)`` at ``indent``: its arrays renamed to
    the call's, and each of its local names given the prefix ``e_``, which no name of the
    function it is written into has."""
    fn = ast.parse(derivatives).body[0]
    assert isinstance(fn, ast.FunctionDef)
    local = {n.id for n in ast.walk(fn) if isinstance(n, ast.Name)
             and isinstance(n.ctx, ast.Store)}
    assert not any(isinstance(n, ast.Return) for n in ast.walk(fn))
    lines = derivatives.split("\n")
    body = lines[lines.index("    s0 = 0.0"):]
    names = re.compile(r"(?<![\w.])(" + "|".join(sorted(local, key=len, reverse=True))
                       + r")\b") if local else None
    out = []
    for ln in body:
        ln = names.sub(r"e_\1", ln) if names else ln
        out.append(indent + re.sub(r"(?<![\w.])dy\[", f"{dy}[",
                                   re.sub(r"(?<![\w.])y\[", f"{y}[", ln[4:])))
    return out


def leaves_source(net: Network) -> str:
    """The module of the patch's own functions: the network's evaluation, its derivatives,
    its scan of all the guards, the Runge–Kutta arithmetic and a guard's value for root
    location, written out (:data:`LEAVES`, and ``evaluate_dy``, which ``_dense`` calls),
    each taking only the parameters it reads.  Both tiers import them from here, so that
    the second calls them as the first compiled them (:data:`IMPORTED_LEAVES`)."""
    rk = rk_source(net.n_states, derivatives_source(net))
    leaves = "\n\n\n".join([evaluate_source(net), derivatives_source(net), scan_source(net),
                            rk, guard_at_source(net)])
    return "\n".join([
        f"# Generated by beac.engine.codegen (version {VERSION}) for the structure "
        f"{structure_key(net)}",
        f"# of patch '{net.patch.id}': its own functions, which both tiers of its kernel "
        "import;",
        "# rebuilt from the patch, never edited.",
        _head(_kernel_source()),
        "from beac.engine.kernel import interp  # noqa: E402, F401",
        "", "",
        _leaf_calls_unread_dropped(leaves),
        ""])


def _import_leaves(net: Network, names: tuple[str, ...]) -> str:
    """The lines of a generated module that import ``names`` from the module of the
    patch's functions (:func:`leaves_source`), which lies beside it."""
    return (f"_codegen.leaves_module(Path(__file__).parent, {leaves_name(net)!r})\n"
            f"from {leaves_name(net)} import {', '.join(names)}  # noqa: E402\n")


def quick_source(net: Network) -> str:
    """The generated module of ``net``'s first tier: the C callback of each of the
    patch's functions (:data:`LEAVES`, imported from :func:`leaves_source`); ``FX``, the
    tuple of those; and ``advance``, which runs the shared kernel (:func:`shared_source`)
    on them."""
    src = _kernel_source()
    lines = src.split("\n")
    a, b, _ = _functions(src)["time_rhs"]
    wrappers = "\n\n\n".join(_wrapper(leaf) for leaf in LEAVES)
    return "\n".join([
        f"# Generated by beac.engine.codegen (version {VERSION}) for the structure "
        f"{structure_key(net)}",
        f"# of patch '{net.patch.id}'; rebuilt from the patch, never edited.",
        _head(src),
        "import warnings  # noqa: E402",
        "from pathlib import Path  # noqa: E402",
        "",
        "from numba import cfunc  # noqa: E402",
        "from numba.core.errors import NumbaExperimentalFeatureWarning  # noqa: E402",
        "",
        "from beac.engine import codegen as _codegen  # noqa: E402",
        "from beac.engine.kernel import advance_types  # noqa: E402",
        "",
        "_S = _codegen.shared_module(Path(__file__).parent)",
        _import_leaves(net, tuple(leaf.name for leaf in LEAVES)),
        "",
        wrappers, "", "",
        f"FX = ({', '.join(_c_name(leaf.name) for leaf in LEAVES)},)",
        '"""The functions above as the shared kernel takes them (see codegen.LEAVES)."""',
        "", "",
        "_ADVANCE = None",
        "", "",
        "def advance(net, tab, st, out, t_end, sample_dt, rtol, atol, max_step):",
        '    """The kernel\'s ``advance`` on this patch\'s functions (its compiled entry'
        ' point,',
        "    found by warm: the dispatcher would type the tuple of functions at every"
        ' call)."""',
        "    return _ADVANCE(FX, net, tab, st, out, t_end, sample_dt, rtol, atol, max_step)",
        "", "",
        "def warm(everything=True):",
        '    """Compile (or load from numba\'s cache) the shared ``advance`` for these functions'
        ' (``everything``: unused, as in the kernel\'s)."""',
        "    global _ADVANCE",
        "    from numba import typeof",
        "",
        "    with warnings.catch_warnings():",
        "        warnings.simplefilter('ignore', NumbaExperimentalFeatureWarning)",
        "        sig = (typeof(FX),) + advance_types()",
        "        _S.advance.compile(sig)",
        "    _ADVANCE = _S.advance.overloads[sig].entry_point",
        "", "",
        _leaf_calls_unread_dropped("\n".join(lines[a:b])),
        "", "",
        f"PATCH_ID = {net.patch.id!r}",
        '"""The patch this kernel was generated from (another of the same structure runs on it '
        'too)."""',
        f"TIER = {QUICK}",
        ""])


def _sizes(net: Network) -> dict[str, int]:
    """The kernel's array lengths that a network's structure fixes (all in its hash)."""
    n_relays = int(net.relays.shape[0])
    return {"y.shape[0]": net.n_states, "y0.shape[0]": net.n_states,
            "gd.shape[0]": int(net.guards.shape[0]), "ops.shape[0]": int(net.ops.shape[0]),
            "relays.shape[0]": n_relays, "relay_state.shape[0]": n_relays,
            "modes.shape[0]": net.n_modes, "snap.shape[0]": net.n_signals}


def _replace_function(src: str, name: str, new: str) -> str:
    """``src`` with the kernel function ``name`` (decorator to the next one) replaced."""
    start = f"@njit(cache=True, _nrt=False)\ndef {name}("
    a = src.index(start)
    b = src.index("\n\n\n", a)
    return src[:a] + new + src[b:]


SHARED = ("guards", "_set_relay", "_log", "fire", "_snapshot", "_keep_start", "_step_factor",
          "scratch")
"""The kernel's functions a generated module imports from :mod:`beac.engine.kernel`
instead of defining its own copies: none of them calls a function the generator
replaces, and none runs often enough in a step for array lengths written in as
constants to matter.  Numba compiles them once, into the interpreter's own cache (filled
by the first run of anything, on the interpreter), rather than once for every patch:
about 2.2 s of pescara's cold compile of 17 s, and the kernel runs as fast (the calls
are linked in as before)."""


def _drop_function(src: str, name: str) -> str:
    """``src`` without the kernel function ``name`` (decorator to the next one)."""
    m = re.search(rf"^@njit\([^)]*\)\ndef {name}\(", src, flags=re.M)
    if m is None:
        raise ValueError(f"the kernel has no function {name!r} to share")
    b = src.index("\n\n\n", m.start())
    return src[:m.start()] + src[b + 3:]


def full_source(net: Network) -> str:
    """The generated module of the second tier: the kernel with its ``evaluate``, its
    Runge–Kutta arithmetic and its scan of all the guards replaced by the patch's
    functions (the large ones imported: :data:`IMPORTED_LEAVES`), and every function
    compiled for this patch."""
    src = _kernel_source()
    a = src.index(_EVAL_START[:-len("evaluate(")] + "_interpreted(")
    b = src.index("\n\n\n@njit", a)
    head, interp, tail = src[:a], src[a:b], src[b:]
    _, combine, error, _ = rk_source(net.n_states, derivatives_source(net)).split("\n\n\n")
    for name, new in (("_combine", combine), ("_error", error),
                      ("_guard_at", guard_at_source(net))):
        tail = _replace_function(tail, name, new)
    # the shared functions, and those the imported ones replace (the interpreter's
    # evaluate is _interpreted now, and evaluate_dy is not the kernel's)
    for name in (*SHARED, *(f for f in IMPORTED_LEAVES if f"\ndef {f}(" in tail)):
        tail = _drop_function(tail, name)
    head += (f"from beac.engine.kernel import {', '.join(SHARED)}  # noqa: E402  "
             "(shared: see codegen.SHARED)\n"
             "from pathlib import Path  # noqa: E402\n\n"
             "from beac.engine import codegen as _codegen  # noqa: E402\n\n"
             + _import_leaves(net, IMPORTED_LEAVES) + "\n\n")
    # the array lengths the structure fixes, as constants: the compiler unrolls the loops
    # over the states and writes the copies out
    for expr, size in _sizes(net).items():
        head, tail = (re.sub(r"\b" + re.escape(expr), str(size), x) for x in (head, tail))
    interp = interp.replace("\nevaluate_init = evaluate\n", "\nevaluate_init = _interpreted\n", 1)
    assert "evaluate_init = _interpreted" in interp
    return (f"# Generated by beac.engine.codegen (version {VERSION}) for the structure "
            f"{structure_key(net)}\n# of patch '{net.patch.id}'; rebuilt from the patch, "
            "never edited.\n" + head + interp + _leaf_calls_unread_dropped(tail)
            + f"\n\nPATCH_ID = {net.patch.id!r}\n\"\"\"The patch this kernel was generated "
            f"from (another of the same structure runs on it too).\"\"\"\nTIER = {FULL}\n")


# -- compile and load -----------------------------------------------------------------
def _module_file(net: Network, tier: int = FULL) -> Path:
    return cache_dir() / f"{module_name(net, tier)}.py"


def module_path(net: Network, tier: int = FULL) -> Path:
    """The generated module's file of ``tier``, written if need be (once: see
    :func:`_write_once`)."""
    path = _module_file(net, tier)
    leaves = path.with_name(f"{leaves_name(net)}.py")
    if not leaves.exists():
        _write_once(leaves, leaves_source(net))      # (both tiers import it)
    if not path.exists():
        _write_once(path, (quick_source if tier == QUICK else full_source)(net))
        evict(path.parent, keep=path)
    return path


def evict(directory: Path, *, keep: Path | None = None, limit: int | None = None) -> list[str]:
    """Remove the generated kernels past ``limit`` (:data:`MAX_CACHED`) in ``directory``,
    least recently used first (a load touches its marker), with their numba caches; never
    ``keep`` or a kernel this process has loaded.  The module of a patch's functions
    (:func:`leaves_source`) goes with the last of its two tiers.  Returns the names
    removed."""
    limit = MAX_CACHED if limit is None else limit
    removed = []
    for f in _by_use(directory)[limit:]:
        if f == keep or f.stem in _loaded:
            continue
        _remove(f, _marker(f), f.with_suffix(".lock"))
        removed.append(f.stem)
    if removed:
        keys = {f.stem.removeprefix("beac_kernel_").removesuffix(_QUICK_SUFFIX)
                for f in directory.glob("beac_kernel_*.py")}
        for f in directory.glob(f"{LEAVES_PREFIX}*.py"):
            if f.stem.removeprefix(LEAVES_PREFIX) not in keys and f.stem not in _loaded:
                _remove(f)
                removed.append(f.stem)
    return removed


def _remove(module: Path, *others: Path) -> None:
    """Delete a generated module, its numba cache files and ``others`` (what is gone
    already, or cannot be deleted, is passed over)."""
    for g in (module, *others, *(module.parent / "__pycache__").glob(f"{module.stem}.*")):
        with contextlib.suppress(OSError):
            g.unlink()


def _marker(path: Path) -> Path:
    return path.with_suffix(".ok")


def _by_use(directory: Path) -> list[Path]:
    """The generated modules in ``directory``, the most recently used first (a load
    touches its marker; a module never compiled counts from when it was written)."""
    mods = []
    for f in directory.glob("beac_kernel_*.py"):
        with contextlib.suppress(OSError):
            used = _marker(f) if _marker(f).exists() else f
            mods.append((used.stat().st_mtime, f))
    mods.sort(reverse=True)
    return [f for _, f in mods]


def _compiled_on_disk(path: Path) -> bool:
    """Whether the module at ``path`` is there, was compiled, and numba's cache of it is
    there too (importing it then loads that cache instead of compiling)."""
    return path.exists() and _marker(path).exists() and any(
        (path.parent / "__pycache__").glob(f"{path.stem}.*.nbi"))


def preload(limit: int) -> list[str]:
    """Load the ``limit`` most recently used kernels that are compiled in the cache, as a
    sweep worker does when it starts: the first batch of a sweep of a patch run lately
    then starts on its kernel without loading it (about 0.1 s of the worker's core for
    pescara's).  A kernel that fails to load is skipped.  Returns the names loaded
    (:func:`patch_of` names the patch each was generated from)."""
    names = []
    for f in _by_use(cache_dir()):
        if len(names) >= limit:
            break
        if not _compiled_on_disk(f):
            continue                    # loading it would compile it here
        if f.stem.endswith(_QUICK_SUFFIX) and _compiled_on_disk(
                f.with_name(f.name.replace(_QUICK_SUFFIX, ""))):
            continue                    # its second tier is there
        try:
            _import(f)
        except Exception:
            log.warning("preloading the generated kernel %s failed", f.name, exc_info=True)
            continue
        names.append(f.stem)
    return names


def patch_of(name: str) -> str | None:
    """The id of the patch the loaded kernel ``name`` was generated from (None: not
    loaded)."""
    mod = _loaded.get(name)
    return None if mod is None else getattr(mod, "PATCH_ID", None)


_loaded: dict[str, types.ModuleType] = {}
_load_lock = threading.RLock()


def _exec(path: Path) -> types.ModuleType:
    """Import the module at ``path`` under its file's name (numba's cache finds a
    function's globals by its module's name)."""
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = mod
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        sys.modules.pop(path.stem, None)
        raise
    return mod


def _exec_once(path: Path, *, warm: bool = False) -> types.ModuleType:
    """The module at ``path``, imported once per process (see :func:`_exec`); with
    ``warm``, its ``advance`` compiled or loaded from numba's cache first."""
    with _load_lock:
        mod = _loaded.get(path.stem)
        if mod is None:
            mod = _exec(path)
            if warm:
                try:
                    mod.warm(False)
                except BaseException:
                    sys.modules.pop(path.stem, None)
                    raise
            _loaded[path.stem] = mod
        return mod


def _import(path: Path) -> types.ModuleType:
    """A generated kernel, loaded once per process, its ``advance`` ready to call."""
    return _exec_once(path, warm=True)


_SUBPROCESS = (
    "import importlib.util, sys\n"
    "spec = importlib.util.spec_from_file_location(sys.argv[2], sys.argv[1])\n"
    "mod = importlib.util.module_from_spec(spec)\n"
    "sys.modules[sys.argv[2]] = mod\n"
    "spec.loader.exec_module(mod)\n"
    "import time; t = time.perf_counter(); mod.warm(False)\n"
    "if hasattr(mod, 'warm_lanes'): mod.warm_lanes()   # (the second tier's sweep entry)\n"
    "print(time.perf_counter() - t)\n")


def compile_in_subprocess(path: Path) -> float:
    """Compile the module at ``path`` into numba's cache in a process of its own (the
    caller's GIL and numba's compiler lock stay free); returns the wall time."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _SUBPROCESS, str(path), path.stem],
                          capture_output=True, text=True, timeout=COMPILE_TIMEOUT, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling {path.name} failed: {proc.stderr.strip()[-2000:]}")
    _marker(path).write_text("ok\n", encoding="utf-8")
    return time.perf_counter() - t0


def _write_once(path: Path, text: str) -> None:
    """Write ``path`` unless it exists (numba's cache is keyed on a source file's time
    stamp, so an existing file is never rewritten); another process writing it at the same
    moment keeps its own."""
    if path.exists():
        return
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    try:
        os.link(tmp, path)
    except FileExistsError:
        pass
    except OSError:
        if not path.exists():
            os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


SHARED_PREFIX = "beac_shared_"


def shared_module(directory: Path) -> types.ModuleType:
    """The shared kernel (:func:`shared_source`) of this version, written into
    ``directory`` if need be and loaded (once per process).  Its numba cache fills on
    the first generated kernel compiled there; the shared modules of other versions are
    removed when this one is written."""
    path = directory / f"{SHARED_PREFIX}{_SOURCES_DIGEST.hex()[:24]}.py"
    with _load_lock:
        if path.stem not in _loaded and not path.exists():
            _write_once(path, shared_source())
            for old in directory.glob(f"{SHARED_PREFIX}*.py"):
                if old != path:
                    _remove(old)
        return _exec_once(path)


def leaves_module(directory: Path, name: str) -> types.ModuleType:
    """The module of a patch's functions named ``name`` (:func:`leaves_source`), in
    ``directory``, loaded once per process, under its name, for the tiers of its kernel to
    import from.  Loading it compiles nothing: its functions compile (or load from numba's
    cache) when a tier's entry point that calls them does."""
    return _exec_once(directory / f"{name}.py")


def load(net: Network, tier: int = FULL, *,
         subprocess_compile: bool = True) -> types.ModuleType:
    """The generated kernel of ``net`` of ``tier``, compiled if need be (this call waits).

    A cold compile runs in a subprocess unless ``subprocess_compile`` is false; a
    cached one is loaded here.
    """
    if not supported(net):
        raise ValueError(f"patch '{net.patch.id}' is too large for a generated kernel "
                         f"({net.ops.shape[0] + net.n_states} evaluation entries, at most "
                         f"{MAX_SEQUENCE})")
    path = module_path(net, tier)
    if subprocess_compile and path.stem not in _loaded and not _marker(path).exists():
        # one compile per kernel across processes: a sweep's workers that all ask for it
        # wait for the first one's (and then load its cache) instead of compiling it too
        with open(path.with_suffix(".lock"), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                if not _marker(path).exists():
                    compile_in_subprocess(path)
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)
    mod = _import(path)
    if not _marker(path).exists():
        _marker(path).write_text("ok\n", encoding="utf-8")
    with contextlib.suppress(OSError):
        # its last use, for evict: the marker's time (numba keys its cache on the module's)
        os.utime(_marker(path))
    return mod


def on_disk(net: Network, tier: int = FULL) -> bool:
    """True when ``net``'s generated kernel of ``tier`` is compiled in the cache:
    :func:`load` then loads it (0.1–0.3 s for pescara) rather than compiling it."""
    return supported(net) and _compiled_on_disk(_module_file(net, tier))


def loaded(net: Network) -> types.ModuleType | None:
    """The best generated kernel of ``net`` this process has (the second tier before the
    first), or None."""
    if not supported(net):
        return None
    return _loaded.get(module_name(net, FULL)) or _loaded.get(module_name(net, QUICK))


_queue: queue.SimpleQueue[tuple[Network, int, Future[types.ModuleType]]] = queue.SimpleQueue()
_worker: threading.Thread | None = None
_futures: dict[tuple[str, int], Future[types.ModuleType]] = {}
_futures_lock = threading.Lock()


def request(net: Network) -> Future[types.ModuleType] | None:
    """Start (once per structure, tier and process) building ``net``'s next generated
    kernel in the background, and return its future: the first tier if this process has
    neither (the second when that is compiled on disk already: a load), the second if
    it has the first.  None for a network too large to write out, when the second tier
    is loaded, or while ``MAX_WAITING`` compiles already wait.  Compiles run one at a
    time on one daemon thread (a machine of two cores runs sessions too), so a process
    that ends does not wait for one; the first tier's, once built, queues the second's."""
    if not supported(net):
        return None
    have = loaded(net)
    if have is not None:
        return None if tier_of(have) == FULL else _enqueue(net, FULL, bounded=True)
    key = structure_key(net)
    with _futures_lock:     # asked before: no look at the disk (a sweep asks every point)
        fut = _futures.get((key, QUICK)) or _futures.get((key, FULL))
    if fut is not None:
        return fut
    return _enqueue(net, FULL if on_disk(net, FULL) else QUICK, bounded=True)


def _enqueue(net: Network, tier: int, *, bounded: bool) -> Future[types.ModuleType] | None:
    global _worker
    key = (structure_key(net), tier)
    with _futures_lock:
        fut = _futures.get(key)
        if fut is None:
            if bounded and _queue.qsize() >= MAX_WAITING:
                return None
            fut = Future()
            _futures[key] = fut
            _queue.put((net, tier, fut))
            if _worker is None:
                _worker = threading.Thread(target=_work, name="beac-kernel", daemon=True)
                _worker.start()
        return fut


def _work() -> None:
    while True:
        net, tier, fut = _queue.get()
        try:
            fut.set_result(_build(net, tier))
        except Exception as exc:   # the simulation stays on the kernel it has
            fut.set_exception(exc)
            continue
        if tier == QUICK:
            _enqueue(net, FULL, bounded=False)


def _build(net: Network, tier: int) -> types.ModuleType:
    try:
        return load(net, tier)
    except Exception:
        log.warning("generated kernel (tier %d) for patch '%s' failed; it runs on the "
                    "kernel it has", tier, net.patch.id, exc_info=True)
        raise


__all__ = ["cache_dir", "structure_key", "quick_source", "full_source", "shared_source",
           "QUICK", "FULL", "tier_of", "load", "loaded", "on_disk", "request",
           "kernel_choice", "supported", "evict", "preload", "patch_of"]
