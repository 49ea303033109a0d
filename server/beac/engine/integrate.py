"""Integration in chunks: ``Simulation.advance(t_end) -> Chunk``.

A :class:`Simulation` owns the solver state of one machine (states, modes,
relay positions, lamps, the dense segment of the last step) and advances it
through the compiled kernel.  Chunks only decide where results are reported:
the step sequence is the same for one call to ``T`` and for N calls to
``T/N``, so the states agree bit for bit and event times do not depend on
chunk boundaries.  A change of settings restarts the integration exactly at
the present time (the last ``t_end``), from the interpolated state.

Times here are *computer* time (the BEAC's seconds) unless a name says
``real`` (the machine's seconds, computer time / alpha_t).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from functools import lru_cache
from types import ModuleType

import numpy as np

from . import codegen
from . import kernel as K
from .compile import Network
from .elements import EVENT_NAMES, LINEAR_RANGE_V
from .errors import IntegrationError, SettingError

MAX_DURATION = 1e6
"""Longest computer time one advance may cover (s): about 11.6 days of BEAC time."""
MAX_SAMPLES = 5_000_000
"""Largest number of samples one advance may return."""


@dataclass(frozen=True, slots=True)
class Event:
    """A switching of the machine at an exact computer time.

    ``signals`` holds every signal (volts) at that instant, just before the
    switching: a stroke's end or a burn's end is read exactly from it.
    """

    t: float
    kind: str
    element: str
    value: int
    signals: np.ndarray | None = field(default=None, compare=False, repr=False)

    def to_dict(self) -> dict[str, object]:
        return {"t": self.t, "kind": self.kind, "element": self.element, "value": self.value}


@lru_cache(maxsize=256)
def _hits(table: tuple[str, ...], wanted: frozenset[str]) -> np.ndarray:
    """Which names of a log's table are ``wanted`` (kept: a sweep's metrics ask each
    point's log the same questions)."""
    hit = np.array([x in wanted for x in table], bool)
    hit.flags.writeable = False
    return hit


class EventLog(Sequence[Event]):
    """The events of a chunk as the kernel logged them: arrays, in time order.

    An :class:`Event` object is made only for what a caller reads (indexing or
    iterating builds them once and keeps them); lengths, times and selections by kind or
    element are answered from the arrays.  A chunk of a long run logs thousands of
    switchings, and building an object for each one cost about a quarter of a run's time.
    """

    __slots__ = ("times", "_kinds", "_names", "_code", "_elem", "values", "signals",
                 "_built")

    def __init__(self, times: np.ndarray, code: np.ndarray, elem: np.ndarray,
                 values: np.ndarray, signals: np.ndarray, kinds: tuple[str, ...],
                 names: tuple[str, ...]) -> None:
        self.times = times
        """(n,) computer seconds of the events."""
        self._code = code            # (n,) index into ``kinds``
        self._elem = elem            # (n,) index into ``names``
        self.values = values
        """(n,) each event's value (a mode, a relay's contact, +-1 for an overload)."""
        self.signals = signals
        """(n, n_signals) every signal just before each event."""
        self._kinds = kinds
        self._names = names
        self._built: list[Event] | None = None

    @classmethod
    def empty(cls, n_signals: int) -> EventLog:
        z = np.empty(0, np.int64)
        return cls(np.empty(0), z, z, z, np.empty((0, n_signals)), (), ())

    @classmethod
    def join(cls, logs: Sequence[EventLog]) -> EventLog:
        """One log of several chunks' logs, in order."""
        logs = [lg for lg in logs if len(lg)] or list(logs[:1])
        if len(logs) == 1:
            return logs[0]
        kinds, names = logs[0]._kinds, logs[0]._names
        if all(lg._kinds == kinds and lg._names == names for lg in logs):
            code = [lg._code for lg in logs]
            elem = [lg._elem for lg in logs]
        else:
            kinds = tuple(dict.fromkeys(k for lg in logs for k in lg._kinds))
            names = tuple(dict.fromkeys(n for lg in logs for n in lg._names))
            ki = {k: i for i, k in enumerate(kinds)}
            ni = {n: i for i, n in enumerate(names)}
            code = [np.array([ki[k] for k in lg._kinds], np.int64)[lg._code] for lg in logs]
            elem = [np.array([ni[n] for n in lg._names], np.int64)[lg._elem] for lg in logs]
        return cls(np.concatenate([lg.times for lg in logs]), np.concatenate(code),
                   np.concatenate(elem), np.concatenate([lg.values for lg in logs]),
                   np.concatenate([lg.signals for lg in logs]), kinds, names)

    def __len__(self) -> int:
        return int(self.times.shape[0])

    @property
    def elements(self) -> list[str]:
        """Each event's element (names, without building the events)."""
        names = self._names
        return [names[e] for e in self._elem.tolist()]

    def elements_at(self, idx: np.ndarray) -> list[str]:
        """The elements of the events at the indices ``idx`` (a selection without a new
        log)."""
        names = self._names
        return [names[e] for e in self._elem[idx].tolist()]

    @property
    def kinds(self) -> list[str]:
        """Each event's kind (without building the events)."""
        kinds = self._kinds
        return [kinds[c] for c in self._code.tolist()]

    def _events(self) -> list[Event]:
        if self._built is None:
            kinds, names = self._kinds, self._names
            self._built = [Event(t, kinds[c], names[e], v, self.signals[k])
                           for k, (t, c, e, v) in enumerate(zip(
                               self.times.tolist(), self._code.tolist(), self._elem.tolist(),
                               self.values.tolist(), strict=True))]
        return self._built

    def __getitem__(self, k):  # type: ignore[override]
        if isinstance(k, slice):
            return self._subset(np.arange(len(self))[k])
        return self._events()[k]

    def __iter__(self) -> Iterator[Event]:
        return iter(self._events())

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Sequence) and not isinstance(other, str):
            return list(self) == list(other)
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"EventLog({len(self)} events)"

    def _subset(self, idx: np.ndarray) -> EventLog:
        return EventLog(self.times[idx], self._code[idx], self._elem[idx], self.values[idx],
                        self.signals[idx], self._kinds, self._names)

    def mask(self, *, kind: str | Iterable[str] | None = None,
             element: str | Iterable[str] | None = None) -> np.ndarray:
        """Which events are of these kinds and elements (either may be left out)."""
        keep: np.ndarray | None = None
        for want, table, col in ((kind, self._kinds, self._code),
                                 (element, self._names, self._elem)):
            if want is None:
                continue
            hit = _hits(table, frozenset((want,) if isinstance(want, str) else want))
            part = hit[col] if hit.size else np.zeros(len(self), bool)
            keep = part if keep is None else keep & part
        return np.ones(len(self), bool) if keep is None else keep

    def select(self, *, kind: str | Iterable[str] | None = None,
               element: str | Iterable[str] | None = None) -> EventLog:
        """The events of these kinds and elements."""
        return self._subset(np.flatnonzero(self.mask(kind=kind, element=element)))


@dataclass
class Chunk:
    """What one ``advance`` produced."""

    t0: float
    t1: float
    times: np.ndarray                 # (n,) sample times, computer seconds
    values: np.ndarray                # (n, n_signals) volts
    events: EventLog
    state: np.ndarray                 # states at t1
    status: str = "ok"
    message: str = ""


@dataclass
class SolverOptions:
    rtol: float = 1e-10
    atol: float = 1e-10
    max_step: float = math.inf
    sample_dt: float = 0.01

    def validate(self) -> None:
        for name in ("rtol", "atol", "sample_dt"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise SettingError(f"{name} must be a positive number", field=name)
        if not (self.max_step > 0):
            raise SettingError("max_step must be positive", field="max_step")
        if self.rtol < 1e-14:
            raise SettingError("rtol below 1e-14 is beyond double precision", field="rtol")
        if self.atol < 1e-14:
            # (1e-300 divided by zero in the first step's estimate; 1e-20 asks a state
            # at zero for steps below rounding, and the run halts at its start)
            raise SettingError("atol below 1e-14 V is beyond double precision (a 50 V "
                               "signal rounds to 1e-14 V)", field="atol")


@dataclass
class _Buffers:
    y: np.ndarray
    f: np.ndarray
    modes: np.ndarray
    relay_state: np.ndarray
    pend_t: np.ndarray
    pend_target: np.ndarray
    lamp_on: np.ndarray
    lamp_t: np.ndarray
    fs: np.ndarray
    is_: np.ndarray
    seg_y0: np.ndarray
    seg_F: np.ndarray
    seg_modes: np.ndarray
    seg_relays: np.ndarray
    pend_g: np.ndarray
    pass_t: np.ndarray
    extra: dict[str, float] = field(default_factory=dict)

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The state bundle ``advance`` takes (its order is the fields')."""
        return tuple(getattr(self, name) for name in STATE_FIELDS)


STATE_FIELDS = ("y", "f", "modes", "relay_state", "pend_t", "pend_target", "lamp_on",
                "lamp_t", "fs", "is_", "seg_y0", "seg_F", "seg_modes", "seg_relays",
                "pend_g", "pass_t")
"""The fields of a simulation's state, in the order of the kernel's state bundle."""
TAB = K.DOP_TAB
"""The Runge–Kutta tables, as ``advance`` takes them."""


@dataclass
class _Taken:
    """What the kernel's calls of one run have written: samples, kept events, and
    whether the run halted."""

    times: list[np.ndarray] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)
    parts: list[tuple[np.ndarray, ...]] = field(default_factory=list)
    halted: bool = False


REUSE_BYTES = 16 << 20
"""An output bundle up to this size is kept by its thread for the next call of the same
shape (see :func:`_outputs`)."""
_kept = threading.local()


def _outputs(net: Network, lanes: tuple[int, ...], n_est: int,
             cap: int) -> tuple[np.ndarray, ...]:
    """The kernel's output bundle (samples, events) for ``n_est`` samples and ``cap``
    events, with the leading axes ``lanes``.

    The last bundle of at most :data:`REUSE_BYTES` a thread asked for is given to it
    again for the same shape (what a call wrote is copied out before the next call:
    :meth:`Simulation._take`).  Fresh, a lane group's bundle (8 MB of event buffers) is
    mapped anew at every group where the C library keeps its mmap threshold fixed: a Dask
    worker sets ``MALLOC_TRIM_THRESHOLD_``, and there the pages' faults took 7 % of a
    worker's time on pescara's sweep."""
    key = (net.n_signals, lanes, n_est, cap)
    kept = getattr(_kept, "bundle", None)
    if kept is not None and kept[0] == key:
        return kept[1]
    out = (np.empty((*lanes, n_est)), np.empty((*lanes, n_est, net.n_signals)),
           np.empty((*lanes, cap)), np.empty((*lanes, cap, 3), np.int64),
           np.empty((*lanes, cap, net.n_signals)))
    if output_bytes(net, n_est, cap) * math.prod(lanes) <= REUSE_BYTES:
        _kept.bundle = (key, out)
    return out


def output_bytes(net: Network, n_est: int, cap: int | None = None) -> int:
    """The bytes of one lane's output bundle (:func:`_outputs`): ``n_est`` samples and
    ``cap`` events (by default a simulation's ``EVENT_CAP``)."""
    cap = Simulation.EVENT_CAP if cap is None else cap
    return 8 * (n_est * (1 + net.n_signals) + cap * (1 + 3 + net.n_signals))


@dataclass(frozen=True)
class _EventTables:
    """Name tables of a network's event log: kernel codes to kinds, indices to elements
    (worked out once per network and shared by its simulations)."""

    kinds: tuple[str, ...]
    names: tuple[str, ...]
    kind_of: np.ndarray           # kernel code -> index in kinds
    elem_of: np.ndarray           # (kernel code, the index it logs) -> index in names
    name_signal: np.ndarray       # index in names -> its signal (-1: none)
    kind_limit: np.ndarray        # kinds that are limiter or clip engagements
    kind_overload: np.ndarray
    _rules: dict[frozenset[str], np.ndarray] = field(default_factory=dict, compare=False)

    @classmethod
    def of(cls, net: Network) -> _EventTables:
        tables = net._event_tables
        if isinstance(tables, cls):
            return tables
        kinds = tuple(dict.fromkeys(EVENT_NAMES.values()))
        ki = {k: i for i, k in enumerate(kinds)}
        kind_of = np.full(max(EVENT_NAMES) + 1, -1, np.int64)
        for code, kind in EVENT_NAMES.items():
            kind_of[code] = ki[kind]
        names = tuple(dict.fromkeys([*net.op_index, *net.relay_index, *net.watch_index]))
        ni = {n: i for i, n in enumerate(names)}

        # the kernel logs an op's index, a relay's (G_RELAY) or a watch's (G_WATCH)
        width = 1 + max((i for ix in (net.op_index, net.relay_index, net.watch_index)
                         for i in ix.values()), default=0)
        elem_of = np.full((kind_of.size, width), -1, np.int64)
        for code in range(kind_of.size):
            index = {K.G_RELAY: net.relay_index, K.G_WATCH: net.watch_index}.get(
                code, net.op_index)
            for name, i in index.items():
                elem_of[code, i] = ni[name]
        tables = cls(kinds, names, kind_of, elem_of,
                     np.array([net.signal_index.get(n, -1) for n in names], np.int64),
                     np.array([k.startswith("limit") for k in kinds], bool),
                     np.array([k in ("overload", "overload_end") for k in kinds], bool))
        net._event_tables = tables
        return tables

    def keep_rule(self, keep: frozenset[str]) -> np.ndarray:
        """Per (kernel code, index): 1 keeps the event, 0 drops it, ``2 + s`` keeps it when
        signal ``s`` is past the linear range at it.  Kept: the events of the elements
        ``keep``, every overload, and every glow-tube clip (a limit engaging past 50 V,
        not a diode limiter's).  Worked out once per set of elements."""
        rule = self._rules.get(keep)
        if rule is not None:
            return rule
        named = np.array([n in keep for n in self.names], bool)
        kind = self.kind_of[:, None]
        elem = np.maximum(self.elem_of, 0)
        real = (self.elem_of >= 0) & (kind >= 0)
        sig = self.name_signal[elem]
        wanted = real & (named[elem] | self.kind_overload[kind])
        glow = real & ~wanted & self.kind_limit[kind] & (sig >= 0)
        rule = np.where(wanted, 1, np.where(glow, 2 + sig, 0))
        self._rules[keep] = rule
        return rule


class Simulation:
    """One machine integrating one compiled network."""

    EVENT_CAP = 4096

    def __init__(self, net: Network, params: np.ndarray, options: SolverOptions | None = None,
                 *, t0: float = 0.0, kernel: str | ModuleType | None = None) -> None:
        self.net = net
        self.kernel: ModuleType = K
        """The compiled code whose ``advance`` this simulation runs: the op-table
        interpreter (:mod:`beac.engine.kernel`) or the patch's generated kernel
        (:mod:`beac.engine.codegen`).  A restart (modes, first step size) and the read-outs
        between chunks run on the interpreter either way: they are rare, the two give the
        same numbers, and the generated module then compiles ``advance`` only."""
        self._pending: Future[ModuleType] | None = None
        if isinstance(kernel, ModuleType):
            self.kernel = kernel
        elif codegen.kernel_choice(kernel) == "generated":
            ready = codegen.loaded(net)
            if ready is not None:
                self.kernel = ready
            if ready is None or codegen.tier_of(ready) != codegen.FULL:
                # built in the background; until then the interpreter (or the first
                # tier) runs (see advance)
                self._pending = codegen.request(net)
        self.options = options or SolverOptions()
        self.options.validate()
        self.p = np.ascontiguousarray(params, dtype=np.float64)
        n, nm, nr, nl = net.n_states, net.n_modes, len(net.relay_index), net.n_lamps
        self.b = _Buffers(
            y=net.initial_state(self.p), f=np.zeros(n), modes=np.zeros(nm, np.int64),
            relay_state=np.zeros(nr, np.int64), pend_t=np.full(nr, np.inf),
            pend_target=np.zeros(nr, np.int64), lamp_on=np.zeros(nl, np.int64),
            lamp_t=np.full(nl, np.nan), fs=np.zeros(K.N_FS), is_=np.zeros(K.N_IS, np.int64),
            seg_y0=np.zeros(n),
            seg_F=np.zeros((7, n)), seg_modes=np.zeros(nm, np.int64),
            seg_relays=np.zeros(nr, np.int64),
            pend_g=np.zeros(len(net.guards) + nr + 1, np.int64),
            pass_t=np.full(len(net.guards), np.inf))
        self.t = float(t0)
        self.halted: str | None = None
        self.kernel_seconds = 0.0
        """Wall time spent inside the compiled kernel (for benchmarks)."""
        self.event_elements: frozenset[str] | None = None
        """When set, chunks keep only the events of these elements (and every overload
        and glow-tube clip): a sweep point keeps what its metrics read.  Every event
        still happens."""
        self._tables = _EventTables.of(net)
        self._restart(self.t, fresh=True)

    # -- state -------------------------------------------------------------------
    def _restart(self, t: float, *, fresh: bool = False) -> None:
        b = self.b
        net = self.net
        if not fresh and b.is_[K.I_SEG_OK] == 1 and b.fs[K.F_SEG_T0] <= t <= b.fs[K.F_SEG_END]:
            y = np.empty_like(b.y)
            K.state_at(float(t), b.fs, b.seg_y0, b.seg_F, y)
            b.y[:] = y
            b.modes[:] = b.seg_modes
            b.relay_state[:] = b.seg_relays
        n_sig = net.n_signals
        v = np.zeros(n_sig)
        raw = np.zeros(n_sig)
        aux = np.zeros(len(net.ops))
        dy = np.zeros(net.n_states)
        dr = np.zeros(net.n_states)
        K.init_modes(net.ops, net.args, net.seq, net.guards, net.relays, self.p,
                               float(t), b.y, b.modes, b.relay_state, b.lamp_on, b.lamp_t, v,
                               raw, aux, dy, dr)
        b.f[:] = dy
        b.fs[K.F_T] = t
        b.fs[K.F_LAST_EV] = -np.inf
        b.pend_t[:] = np.inf
        b.is_[K.I_NPEND] = 0
        b.pass_t[:] = np.inf            # crossings of the trajectory left behind
        b.is_[K.I_NPASS] = 0
        b.is_[K.I_SEG_OK] = 0
        dt = self.options.sample_dt
        b.is_[K.I_NEXT_K] = 0 if fresh and t == 0.0 else int(math.floor(t / dt + 1e-9)) + 1
        if fresh and t != 0.0:
            b.is_[K.I_NEXT_K] = int(math.ceil(t / dt - 1e-9))
        o = self.options
        h = K.initial_step(net.ops, net.args, net.seq, self.p, float(t), b.y, b.f,
                                     b.modes, b.relay_state, float(o.rtol), float(o.atol),
                                     float(o.max_step), v, raw, aux, dy.copy(), dr)
        b.fs[K.F_H] = h if h > 0 else 1e-6

    def _adopt(self) -> None:
        """Run on the generated kernel from now on (a chunk boundary: both kernels use the
        same buffers and give the same numbers, so the run goes on as it was)."""
        fut, self._pending = self._pending, None
        if fut is not None and fut.exception() is None:
            self.kernel = fut.result()
            if codegen.tier_of(self.kernel) != codegen.FULL:
                self._pending = codegen.request(self.net)   # the second tier, next

    @property
    def kernel_name(self) -> str:
        """``interpreter``, ``generated``, or ``compiling`` (interpreter until ready)."""
        if self.kernel is not K:
            return "generated"
        return "compiling" if self._pending is not None else "interpreter"

    @property
    def state(self) -> np.ndarray:
        """States at ``self.t``."""
        b = self.b
        if b.is_[K.I_SEG_OK] == 1 and b.fs[K.F_SEG_T0] <= self.t <= b.fs[K.F_SEG_END]:
            out = np.empty_like(b.y)
            K.state_at(float(self.t), b.fs, b.seg_y0, b.seg_F, out)
            return out
        return b.y.copy()

    def signals(self) -> np.ndarray:
        """Every signal (volts) at ``self.t``."""
        b = self.b
        seg = b.is_[K.I_SEG_OK] == 1 and b.fs[K.F_SEG_T0] <= self.t <= b.fs[K.F_SEG_END]
        modes = b.seg_modes if seg else b.modes
        relays = b.seg_relays if seg else b.relay_state
        net = self.net
        v, _ = K.signals(net.ops, net.args, net.seq, self.p, self.state, modes,
                                   relays, net.n_signals)
        return v

    @property
    def relay_state(self) -> dict[str, bool]:
        b = self.b
        seg = b.is_[K.I_SEG_OK] == 1 and b.fs[K.F_SEG_T0] <= self.t <= b.fs[K.F_SEG_END]
        rs = b.seg_relays if seg else b.relay_state
        return {rid: bool(rs[i]) for rid, i in self.net.relay_index.items()}

    @property
    def lamps(self) -> dict[str, float | None]:
        """Overload lamps: the computer time each lit, or None if dark."""
        b = self.b
        return {eid: (float(b.lamp_t[i]) if b.lamp_on[i] and b.lamp_t[i] <= self.t else None)
                for eid, i in self.net.lamp_index.items()}

    @property
    def stats(self) -> dict[str, int]:
        b = self.b
        return {"steps": int(b.is_[K.I_NSTEP]), "rejected": int(b.is_[K.I_NREJ]),
                "rhs_evaluations": int(b.is_[K.I_NRHS])}

    def set_params(self, params: np.ndarray) -> None:
        """New settings from the present time on (restarts at ``self.t``)."""
        p = np.ascontiguousarray(params, dtype=np.float64)
        if p.shape != self.p.shape:
            raise SettingError("parameter vector of the wrong shape for this network")
        self.p = p
        self._restart(self.t)

    def reset(self) -> None:
        """Back to t = 0 at the initial conditions; lamps out (the RESET switch)."""
        self.b.y[:] = self.net.initial_state(self.p)
        self.b.lamp_on[:] = 0
        self.b.lamp_t[:] = np.nan
        self.b.relay_state[:] = 0
        self.b.modes[:] = 0
        self.halted = None
        self.t = 0.0
        self._restart(0.0, fresh=True)

    # -- running -----------------------------------------------------------------
    def advance(self, t_end: float) -> Chunk:
        """Integrate until ``t_end`` (computer seconds); return what happened."""
        n_est = self._begin(t_end)
        t0 = self.t
        net = self.net
        out = _outputs(net, (), n_est, self.EVENT_CAP)
        taken = _Taken()
        net_b = (net.ops, net.args, net.seq, net.guards, net.relays, self.p)
        state = self.b.arrays()
        o = self.options
        args = (float(t_end), float(o.sample_dt), float(o.rtol), float(o.atol),
                float(o.max_step))
        while True:
            tk = time.perf_counter()
            n_out, n_ev, st = self.kernel.advance(net_b, TAB, state, out, *args)
            self.kernel_seconds += time.perf_counter() - tk
            if self._take(out, n_out, n_ev, st, taken):
                break
        return self._end(t0, t_end, taken)

    def _begin(self, t_end: float) -> int:
        """Check that the machine can run until ``t_end``; the samples it may take then.
        A generated kernel finished in the background is adopted here."""
        if (isinstance(t_end, bool) or not isinstance(t_end, int | float)
                or not math.isfinite(t_end)):
            raise SettingError(f"end time {t_end!r} is not a finite number", field="until")
        if t_end < self.t:
            raise SettingError(f"end time {t_end:g} s is before the present time {self.t:g} s",
                               field="until")
        if t_end - self.t > MAX_DURATION:
            raise SettingError(f"a run of {t_end - self.t:g} s of computer time is more than "
                               f"the {MAX_DURATION:g} s one call may cover", field="until")
        dt = self.options.sample_dt
        n_est = int((t_end - self.t) / dt) + 2
        if n_est > MAX_SAMPLES:
            raise SettingError(f"{n_est} samples at sample_dt={dt:g} s is more than "
                               f"{MAX_SAMPLES}: raise sample_dt or shorten the run",
                               field="sample_dt")
        if self.halted:
            raise IntegrationError(f"the machine halted ({self.halted}); RESET to run again")
        if self._pending is not None and self._pending.done():
            self._adopt()
        return n_est

    def _take(self, out: tuple[np.ndarray, ...], n_out: int, n_ev: int, st: int,
              taken: _Taken) -> bool:
        """Keep what one kernel call wrote to ``out``; whether the run is over (done, or
        halted with its message kept in ``self.halted``)."""
        if n_out:
            taken.times.append(out[0][:n_out].copy())
            taken.values.append(out[1][:n_out].copy())
        self._log(out[2], out[3], out[4], min(n_ev, out[2].shape[0]), taken.parts)
        if st in (K.ST_EVENTS_FULL, K.ST_SAMPLES_FULL):
            return False
        if st != K.ST_DONE:
            self.halted = self._halt_message(st)
            taken.halted = True
        return True

    def _end(self, t0: float, t_end: float, taken: _Taken) -> Chunk:
        """The chunk from ``t0`` of a run that was to end at ``t_end``."""
        self.t = float(self.b.fs[K.F_T]) if taken.halted else float(t_end)
        n_sig = self.net.n_signals
        tt = np.concatenate(taken.times) if taken.times else np.empty(0)
        vv = np.concatenate(taken.values) if taken.values else np.empty((0, n_sig))
        if taken.halted:
            return Chunk(t0, self.t, tt, vv, self._event_log(taken.parts), self.state,
                         "halted", self.halted or "")
        return Chunk(t0, self.t, tt, vv, self._event_log(taken.parts), self.state)

    def _log(self, ev_t: np.ndarray, ev_i: np.ndarray, ev_v: np.ndarray, n: int,
             out: list[tuple[np.ndarray, ...]]) -> None:
        """Keep the ``n`` events the kernel logged (arrays; see :class:`EventLog`)."""
        if n == 0:
            return
        t = self._tables
        code, idx = ev_i[:n, 0], ev_i[:n, 1]
        keep = self.event_elements
        if keep is None:
            out.append((ev_t[:n].copy(), t.kind_of[code], t.elem_of[code, idx],
                        ev_i[:n, 2].copy(), ev_v[:n].copy()))
            return
        rule = t.keep_rule(keep)[code, idx]
        kept = rule == 1
        clip = np.flatnonzero(rule >= 2)
        if clip.size:
            kept[clip] = np.abs(ev_v[clip, rule[clip] - 2]) >= LINEAR_RANGE_V
        sel = np.flatnonzero(kept)
        code, idx = code[sel], idx[sel]
        out.append((ev_t[sel], t.kind_of[code], t.elem_of[code, idx], ev_i[sel, 2],
                    ev_v[sel]))

    def _event_log(self, parts: list[tuple[np.ndarray, ...]]) -> EventLog:
        if not parts:
            return EventLog.empty(self.net.n_signals)
        cols = [np.concatenate(c) if len(parts) > 1 else c[0] for c in zip(*parts, strict=True)]
        t = cols[0]
        if t.size > 1 and np.any(t[1:] < t[:-1]):
            # the kernel logs in time order; should a part ever not be, sort (stably)
            order = np.argsort(t, kind="stable")
            cols = [c[order] for c in cols]
            t = cols[0]
        n = int(np.searchsorted(t, self.t, side="right"))
        t, kind, elem, value, snaps = (c[:n] for c in cols)
        return EventLog(t, kind, elem, value, snaps, self._tables.kinds, self._tables.names)

    def _halt_message(self, st: int) -> str:
        t = float(self.b.fs[K.F_T])
        if st == K.ST_HALT_DIVISOR:
            i = int(self.b.is_[K.I_HALT_EL])
            el = next((eid for eid, k in self.net.op_index.items() if k == i), "?")
            return (f"the divisor of {el} reached zero at t = {t:.6g} s: the divider's loop "
                    "turned unstable (its divisor must stay negative, Fig. 9 note 4)")
        if st == K.ST_HALT_STEP:
            return f"step size underflow at t = {t:.6g} s (the solution is not smooth there)"
        if st == K.ST_HALT_CHATTER:
            return (f"chattering at t = {t:.6g} s: a relay or limiter switches again and again "
                    "at one instant")
        return f"non-finite state at t = {t:.6g} s"


_lanes_warm: set[str] = set()


class Lanes:
    """Simulations of one network advanced together: one kernel call runs them all
    (``advance_lanes``), each on its own parameters, step sizes, modes and events, so
    that a sweep's points share the cost of the call.

    Each lane is its simulation's own ``advance`` on its own arrays: a lane's steps,
    events and samples are those of the simulation run alone, bit for bit.  The
    simulations' state arrays become rows of one array per field (their ``b`` holds
    views of the rows), so each stays a usable simulation, run alone or read after.
    """

    def __init__(self, sims: Sequence[Simulation]) -> None:
        if not sims:
            raise ValueError("lanes need at least one simulation")
        net = sims[0].net
        o = sims[0].options
        key = (o.rtol, o.atol, o.max_step, o.sample_dt)
        for s in sims[1:]:
            if s.net is not net or (s.options.rtol, s.options.atol, s.options.max_step,
                                    s.options.sample_dt) != key:
                raise ValueError("lanes run one network with one set of solver options")
        self.sims = list(sims)
        self.net = net
        stacks = []
        for name in STATE_FIELDS:
            rows = np.stack([getattr(s.b, name) for s in sims])
            for k, s in enumerate(sims):
                setattr(s.b, name, rows[k])
            stacks.append(rows)
        self.state = tuple(stacks)
        self.kernel_seconds = 0.0

    def _kernel(self) -> ModuleType | None:
        """The kernel with ``advance_lanes`` the lanes run on (every kernel of the network
        gives the same numbers): the first simulation's, when it has it."""
        kernel = self.sims[0].kernel
        run = getattr(kernel, "advance_lanes", None)
        if run is None:
            return None
        if kernel.__name__ not in _lanes_warm:
            kernel.warm_lanes()          # loads it from numba's cache, once per process
            _lanes_warm.add(kernel.__name__)
        return kernel

    def advance(self, t_end: float) -> list[Chunk | None]:
        """Integrate every lane that has not halted until ``t_end``; each one's chunk, or
        None for a lane halted before (as :meth:`Simulation.advance` it would refuse)."""
        sims = self.sims
        live = [k for k, s in enumerate(sims) if not s.halted]
        n_est = {k: sims[k]._begin(t_end) for k in live}
        kernel = self._kernel()
        chunks: list[Chunk | None] = [None] * len(sims)
        if kernel is None:               # (the first tier): one call per lane
            for k in live:
                chunks[k] = sims[k].advance(t_end)
            return chunks
        net = self.net
        n = len(sims)
        out = _outputs(net, (n,), max(n_est.values(), default=2), Simulation.EVENT_CAP)
        P = np.stack([s.p for s in sims])
        res = np.zeros((n, 3), np.int64)
        res[live, 2] = K.ST_GO
        t0 = {k: sims[k].t for k in live}
        taken = {k: _Taken() for k in live}
        o = sims[0].options
        args = (float(t_end), float(o.sample_dt), float(o.rtol), float(o.atol),
                float(o.max_step))
        net_b = (net.ops, net.args, net.seq, net.guards, net.relays)
        running = live
        while running:
            tk = time.perf_counter()
            kernel.advance_lanes(net_b, P, TAB, self.state, out, *args, res)
            spent = time.perf_counter() - tk
            self.kernel_seconds += spent
            for k in running:
                sims[k].kernel_seconds += spent / len(running)
                n_out, n_ev, st = (int(x) for x in res[k])
                if not sims[k]._take(tuple(a[k] for a in out), n_out, n_ev, st, taken[k]):
                    res[k, 2] = K.ST_GO
            running = [k for k in running if res[k, 2] == K.ST_GO]
        for k in live:
            chunks[k] = sims[k]._end(t0[k], t_end, taken[k])
        return chunks
