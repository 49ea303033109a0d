"""Patch -> Network: the flat arrays the compiled kernel runs.

Compilation fixes the *structure*: one operation per element, states for the
integrators, guards for every discontinuity (limiter and clip engagement and
release, comparators that drive relays and form friction, multiplier
quadrants, function-generator breakpoints, dividers' divisors, overload
lamps) and a topological order of the algebraic elements.  It rejects
algebraic loops (other than the divider, a single element here, exactly as
the BEAC's multiplier-in-feedback is one amplifier).

The *values* (pot settings, gains, ICs, limits, hardware errors) live in a
separate parameter vector built by :meth:`Network.build_params`, so settings
can change between chunks without recompiling, and a sweep can stack many
parameter vectors of one network along a batch axis.
"""

from __future__ import annotations

import contextlib
import difflib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np

from . import kernel as K
from .elements import (
    GLOW_TUBE_V,
    GUARDS,
    TYPES,
    DeclarationError,
    ElementType,
    Fill,
    error_fields,
)
from .errors import BeacError, CompileError, PatchError, SettingError, finite_float, listing, shown
from .expressions import evaluate, float_function, names_in
from .patch import GROUND, ElementSpec, Patch, check_element_errors
from .scaling import Namespace, channel_factor, namespace, number
from .units import Q_, parse_unit, to_float

NumberFn = Callable[[Any, str, "str | None", str, "str | None"], float]
"""(expression, unit, element, field, dimensionless_as) -> float."""


@lru_cache(maxsize=256)
def _root_of(units: Any) -> float:
    """One ``units`` (multiplicative) in pint's root units.  Pint converts a magnitude by
    multiplying it by this factor, so ``mag * _root_of(units)`` is its conversion to the
    bit, without a quantity made for each magnitude (each point of a sweep has new ones:
    that cost 50 us a value)."""
    return float(Q_(1.0, units).to_root_units().magnitude)


def _root(v: Any) -> float:
    units = getattr(v, "_units", None)      # (a quantity's ``units`` builds an object)
    return float(v) if units is None else float(v.magnitude) * _root_of(units)


@lru_cache(maxsize=256)
def _root_factor(unit: str) -> float:
    return float(Q_(1.0, parse_unit(unit)).to_root_units().magnitude) if unit else 1.0


@lru_cache(maxsize=256)
def _multiplicative_units(units: Any) -> bool:
    """Whether ``units`` are all multiplicative (no offset unit such as degF)."""
    return bool(Q_(1.0, units)._is_multiplicative)


def _multiplicative(v: Any) -> bool:
    units = getattr(v, "_units", None)
    return units is None or _multiplicative_units(units)


def _roots(ns: Namespace) -> dict[str, float] | None:
    """The namespace in SI root magnitudes (None with offset units such as degF).

    The stated values a setting did not override are converted once per patch (their
    roots are kept beside them, see ``scaling._stated``); the rest here."""
    if ns.roots is None:
        stated, known = ns.stated, ns.stated_roots
        if stated and not known and all(_multiplicative(v) for v in stated.values()):
            known.update({k: _root(v) for k, v in stated.items()})
        roots = {}
        for k, v in ns.values.items():
            if k in known and stated.get(k) is v:
                roots[k] = known[k]
            elif _multiplicative(v):
                roots[k] = _root(v)
            else:
                return None
        ns.roots = roots
    return ns.roots


def _reads(expr: Any) -> set[str]:
    """The names an expression of the patch reads (none for a number)."""
    if expr is None or isinstance(expr, int | float):
        return set()
    return names_in(str(expr))


MAX_PLANS = 16
"""Fill plans a network keeps (one per set of parameters and pots a caller changes)."""


class _Plan(NamedTuple):
    """How settings that change the same parameters and pots fill the vector (see
    :meth:`Network._fast_fill`)."""

    base: np.ndarray
    pots: dict[str, float]
    dynamic_pots: tuple[str, ...]
    slots: tuple[tuple[int, Fill, ElementSpec | None, str], ...]
    errors: dict[str, dict[str, float]]
    checks: tuple[str, ...]


UNCLIPPED_V = 1e12
"""The glow tube's place in the unclipped mode: a bound no signal reaches."""

MAX_GAIN = 1e6
"""Largest input gain in magnitude.  A BEAC input is a resistor ratio (0.1 to 10 in the
library's circuits); a gain past a million is a slip, and past about 1e300 its products
overflow double precision."""


@dataclass
class Settings:
    """Run-time settings: what a user may change without editing the patch.

    ``pots`` overrides pot settings (0..1); ``params`` overrides physical
    parameters (quantities or strings with units); ``errors`` maps an element
    id to its hardware-error fields, with ``enabled`` to switch them on or off;
    ``all_errors`` switches every element's errors at once (``None`` keeps
    what the patch says).  ``unclipped`` removes the glow tubes: ideal amplifiers
    without the 51 V clip (a patch's own diode limiters stay), so a run shows how far
    each amplifier would go; their lamps still light past 50 V.  Automatic scaling
    measures the peaks this way.
    """

    pots: dict[str, float] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    errors: dict[str, dict[str, Any]] = field(default_factory=dict)
    all_errors: bool | None = None
    unclipped: bool | None = None

    def copy(self) -> Settings:
        return Settings(dict(self.pots), dict(self.params),
                        {k: dict(v) for k, v in self.errors.items()}, self.all_errors,
                        self.unclipped)


@dataclass(frozen=True)
class Channel:
    name: str
    signal: int
    element: str
    factor: float
    unit: str
    label: str


NAMESPACES_KEPT = 16
"""Namespaces a network keeps, by settings (twice a sweep's lanes: ``jobs.points.LANES``)."""
POT_VALUES_KEPT = 8
"""Sets of pot overrides whose pot values a namespace keeps (see ``Network.pot_values``)."""


@dataclass
class Network:
    """A compiled patch."""

    patch: Patch
    ops: np.ndarray
    args: np.ndarray
    seq: np.ndarray
    guards: np.ndarray
    relays: np.ndarray
    n_params: int
    n_modes: int
    n_lamps: int
    n_states: int
    signal_names: list[str]
    signal_index: dict[str, int]
    op_index: dict[str, int]
    state_index: dict[str, int]
    lamp_index: dict[str, int]
    relay_index: dict[str, int]
    watch_index: dict[str, int]
    _fillers: list[tuple[int, Fill, str]] = field(repr=False, default_factory=list)
    _pint_checked: bool = field(repr=False, default=False)
    _chan_kinds: dict[str, str] | None = field(repr=False, default=None)
    _chan_reads: dict[str, frozenset[str]] = field(repr=False, default_factory=dict)
    _chan_stated: dict[str, Channel] = field(repr=False, default_factory=dict)
    _ns_cache: dict[tuple, Namespace] = field(repr=False, default_factory=dict)
    _plans: dict[tuple, _Plan] = field(repr=False, default_factory=dict)
    _dimless: dict[str, bool] = field(repr=False, default_factory=dict)
    """Expression text -> whether it is dimensionless (see ``_dimensionless``)."""
    _event_tables: Any = field(repr=False, default=None)
    """The names of its event log's codes and indices (``integrate._EventTables``)."""
    _kernel_key: str | None = field(repr=False, default=None)
    """The hash of the structure a generated kernel fixes (:func:`codegen.structure_key`)."""

    @property
    def n_signals(self) -> int:
        return len(self.signal_names)

    @property
    def pot_names(self) -> list[str]:
        return list(self.patch.pots)

    # -- values ---------------------------------------------------------------
    def namespace(self, settings: Settings | None = None) -> Namespace:
        """Parameters, scale factors and derived quantities under ``settings``.

        The last :data:`NAMESPACES_KEPT` are kept: a machine asks for the same namespace
        several times while it builds and after it ran (parameters, channels, metrics),
        and a sweep's lanes build all their machines before any of them has run.
        """
        params = (settings or Settings()).params
        # repr of a 5,000-digit int raises; such a value is refused below, never cached
        key = tuple(sorted((k, repr(v) if not isinstance(v, int) or v.bit_length() < 4000
                            else f"int of {v.bit_length()} bits") for k, v in params.items()))
        cache = self._ns_cache
        ns = cache.get(key)
        if ns is not None:
            return ns
        ns = namespace(self.patch, params)
        if len(cache) >= NAMESPACES_KEPT:
            # the oldest goes (threads may share a network: a race only keeps one more)
            with contextlib.suppress(KeyError, RuntimeError, StopIteration):
                del cache[next(iter(cache))]
        cache[key] = ns
        return ns

    def pot_values(self, settings: Settings | None = None,
                   ns: Namespace | None = None, num: NumberFn | None = None
                   ) -> dict[str, float]:
        """Every pot's setting, from the patch's expressions and the overrides.

        Asked for the settings alone, the answer is kept with their namespace, for the
        last :data:`POT_VALUES_KEPT` sets of pot overrides (a console session's every
        change and hello reads them: pescara's take 2.2 ms with pint; the pots are not in
        the namespace's key, so a knob turned through many values would otherwise keep
        one answer for each)."""
        settings = settings or Settings()
        if ns is None and num is None:
            ns = self.namespace(settings)
            kept_by = ns.memo.setdefault("pot_values", {})
            key = tuple(sorted(settings.pots.items()))
            try:
                kept = kept_by.get(key)
            except TypeError:   # an override of no number: refused below, with its name
                return self.pot_values(settings, ns)
            if kept is None:
                kept = self.pot_values(settings, ns)
                if len(kept_by) >= POT_VALUES_KEPT:
                    # the oldest goes (threads may share a network: a race keeps one more)
                    with contextlib.suppress(KeyError, RuntimeError, StopIteration):
                        del kept_by[next(iter(kept_by))]
                kept_by[key] = kept
            return dict(kept)
        ns = ns or self.namespace(settings)
        num = num or self._slow_numbers(ns)
        for name in settings.pots:
            if name not in self.patch.pots:
                raise SettingError(f"patch '{self.patch.id}' has no pot {shown(name)} (its pots: "
                                   f"{listing(self.patch.pots)})", field=name)
        return {name: self._pot(name, settings, num) for name in self.patch.pots}

    def _pot(self, name: str, settings: Settings, num: NumberFn) -> float:
        """Pot ``name``'s setting (validated), overridden or from its expression."""
        if name in settings.pots:
            val = finite_float(settings.pots[name], error=SettingError,
                               what="a pot setting, a number from 0 to 1", field=name)
            if not 0.0 <= val <= 1.0:
                raise SettingError(f"pot setting {val} is outside 0..1 (a coefficient "
                                   "potentiometer reads 0.000 to 1.000)", field=name)
            return val
        val = num(self.patch.pots[name].setting, "", None, f"pots.{name}", None)
        if not -1e-9 <= val <= 1.0 + 1e-9:
            raise PatchError(
                f"pot setting evaluates to {val:.6g}, outside 0..1: put a gain (input "
                "resistor ratio, e.g. 10) on the input and divide the setting by it",
                source=self.patch.source, field=f"pots.{name}")
        return min(max(val, 0.0), 1.0)

    def error_values(self, settings: Settings | None = None) -> dict[str, dict[str, float]]:
        """Hardware errors in force per element (zero where switched off)."""
        settings = settings or Settings()
        els = self.patch.elements
        for eid, errs in settings.errors.items():
            if eid not in els:
                raise SettingError(f"no element {shown(eid)} in patch '{self.patch.id}'",
                                   field=eid)
            check_element_errors(self.patch, eid, errs, error=SettingError, field_prefix=eid)
        out: dict[str, dict[str, float]] = {}
        for eid, el in els.items():
            known = error_fields(el.type)
            if not known:
                continue
            pat = self.patch.errors.get(eid, {})
            user = settings.errors.get(eid, {})
            enabled = bool(user.get("enabled", pat.get("enabled", False)))
            if settings.all_errors is not None and "enabled" not in user:
                enabled = settings.all_errors
            vals = {}
            for name, ef in known.items():
                v = user.get(name, pat.get(name, ef.default))
                vals[name] = float(v) if enabled else 0.0
            out[eid] = vals
        return out

    def errors_enabled(self, settings: Settings | None = None) -> dict[str, bool]:
        vals = self.error_values(settings)
        return {eid: any(v != 0.0 for v in f.values()) for eid, f in vals.items()}

    def build_params(self, settings: Settings | None = None) -> np.ndarray:
        """The parameter vector for ``settings`` (validated).

        The first vector of a network is evaluated with pint, which checks
        every name, unit and dimension of the patch's expressions.  Later ones
        take a fast path: the same expressions on plain floats in SI root units
        (a sweep builds thousands).  Anything the fast path cannot vouch for
        (a non-finite value, a pot out of range, a division by zero) is
        evaluated again with pint, which raises the error that names the field.
        """
        settings = settings or Settings()
        ns = self.namespace(settings)
        if self._pint_checked and _roots(ns) is not None:
            try:
                p = self._fast_fill(settings, ns)
                if np.all(np.isfinite(p)):
                    return p
            except (ArithmeticError, ValueError, BeacError):
                pass
        try:
            p = self._fill(settings, ns, self._slow_numbers(ns))
        except BeacError as exc:
            raise self._as_written(exc) from None
        self._pint_checked = True
        return p

    def _as_written(self, exc: BeacError) -> BeacError:
        """``exc`` told of the composite element its user wrote, when it is about one of
        the elements the composite was made of (a gain built from the composite's field),
        and with the declared parameter a misspelt name may have meant."""
        message, element = exc.message, exc.element
        unknown = getattr(exc, "unknown", None)
        close = difflib.get_close_matches(unknown, self.patch.unused_parameters, n=1) \
            if unknown else []
        if close:
            message += (f"; did you mean {shown(close[0])}, a parameter the patch declares "
                        "and nothing else reads?")
        el = self.patch.elements.get(element) if element else None
        if el is not None and el.part_of is not None:
            ctype, element = el.part_of
            message += f" (in {shown(el.id)}, part of the {ctype} {element})"
        if message == exc.message:
            return exc
        out = type(exc)(message, source=exc.source, element=element, field=exc.field)
        out.__dict__.update({k: v for k, v in exc.__dict__.items()
                             if k not in ("message", "element")})
        return out

    def _slow_numbers(self, ns: Namespace) -> NumberFn:
        src = self.patch.source

        def num(expr: Any, unit: str, eid: str | None, fld: str, dimless: str | None) -> float:
            return number(expr, ns, unit, source=src, element=eid, field=fld,
                          dimensionless_as=dimless)
        return num

    def _fast_numbers(self, ns: Namespace) -> NumberFn:
        fv = _roots(ns)
        assert fv is not None

        def num(expr: Any, unit: str, eid: str | None, fld: str, dimless: str | None) -> float:
            if isinstance(expr, int | float) and not isinstance(expr, bool):
                return float(expr)
            text = str(expr)
            val = float_function(text)(fv)
            # a dimensionless value read in ``dimless`` (an IC written "-(2.15)": volts)
            # is its own root magnitude, as pint's path reads it; any other is converted
            factor = _root_factor(unit)
            if factor != 1.0 and (dimless is None or not self._dimensionless(text, ns)):
                val /= factor
            if not math.isfinite(val):
                raise ArithmeticError(fld)
            return val
        return num

    def _dimensionless(self, text: str, ns: Namespace) -> bool:
        """Whether expression ``text`` is dimensionless, evaluated once with pint: every
        namespace of the network gives its names the same dimensions (a setting must have
        its parameter's), so its expressions keep theirs."""
        known = self._dimless.get(text)
        if known is None:
            q = evaluate(text, ns.values, source=self.patch.source)
            known = self._dimless[text] = not hasattr(q, "units") or bool(q.dimensionless)
        return known

    def _fill(self, settings: Settings, ns: Namespace, num: NumberFn) -> np.ndarray:
        pots = self.pot_values(settings, ns, num)
        errs = self.error_values(settings)
        p = np.zeros(self.n_params)
        clip = UNCLIPPED_V if settings.unclipped else GLOW_TUBE_V
        els = self.patch.elements
        for idx, fill, eid in self._fillers:
            p[idx] = self._slot(fill, els.get(eid), eid, pots, errs, clip, num)
        self._check_limits(p, self.patch.source)
        return p

    def _slot(self, fill: Fill, el: ElementSpec | None, eid: str, pots: dict[str, float],
              errs: dict[str, dict[str, float]], clip: float, num: NumberFn) -> float:
        """The value of one parameter slot."""
        kind, fld = fill.kind, fill.field
        if kind == "gain":
            i = int(fld or 0)
            inp = el.fields["inputs"][i] if el else None
            assert inp is not None
            unit = "1/s" if el is not None and TYPES[el.type].integrator else ""
            g = num(inp.gain, unit, eid, f"inputs[{i}].gain", "")
            if not abs(g) <= MAX_GAIN:
                raise PatchError(f"gain {g:.6g} is more than {MAX_GAIN:g} in magnitude: an "
                                 "input gain is a resistor ratio (0.1 to 10 in the library's "
                                 "circuits)",
                                 source=self.patch.source, element=eid,
                                 field=f"inputs[{i}].gain")
            return g * (pots[inp.pot] if inp.pot else 1.0)
        if kind == "pot":
            return pots[str(fld)]
        if kind == "volts":
            return num(el.fields[fld], "V", eid, str(fld), "V") if el and fld in el.fields else 0.0
        if kind == "number":
            return num(el.fields[fld], "", eid, str(fld), None) if el and fld in el.fields else 0.0
        if kind == "limit_lo" or kind == "limit_hi":
            side = kind[6:]
            lim = el.fields.get("limit", {}) if el else {}
            bound = -clip if side == "lo" else clip
            if side in lim:
                b = num(lim[side], "V", eid, f"limit.{side}", "V")
                bound = max(b, -clip) if side == "lo" else min(b, clip)
            return bound
        if kind == "error":
            return errs[eid][str(fld)]
        if kind == "clip_lo" or kind == "clip_hi":
            return -clip if kind == "clip_lo" else clip
        if kind == "const":
            return fill.value
        if kind == "point":
            pts = el.fields["points"] if el else []
            j = int(fld or 0)
            n = len(pts)
            return pts[j][0] if j < n else num(pts[j - n][1], "V", eid, f"points[{j - n}]", "V")
        raise AssertionError(kind)  # pragma: no cover

    def _slot_reads(self, fill: Fill, el: ElementSpec | None) -> tuple[set[str], str | None]:
        """The names a slot's expression reads, and the pot it reads (None: none).  The
        other kinds (errors, clips, constants) follow only from what a plan's key fixes."""
        kind, fld = fill.kind, fill.field
        if el is None:
            return set(), None
        if kind == "gain":
            inp = el.fields["inputs"][int(fld or 0)]
            return _reads(inp.gain), inp.pot
        if kind == "pot":
            return set(), str(fld)
        if kind == "volts" or kind == "number":
            return _reads(el.fields.get(str(fld))), None
        if kind == "limit_lo" or kind == "limit_hi":
            return _reads(el.fields.get("limit", {}).get(kind[6:])), None
        if kind == "point":
            pts = el.fields["points"]
            j = int(fld or 0)
            return (_reads(pts[j - len(pts)][1]) if j >= len(pts) else set()), None
        return set(), None

    def _fast_fill(self, settings: Settings, ns: Namespace) -> np.ndarray:
        """The fast path's vector: settings that differ from the last ones only in the
        values of the same parameters and pots (a sweep's points) recompute only the slots
        those values reach; the rest is copied from the first such vector."""
        num = self._fast_numbers(ns)
        key = None if settings.errors else (frozenset(ns.overridden), frozenset(settings.pots),
                                            settings.all_errors, bool(settings.unclipped))
        plan = self._plans.get(key) if key is not None else None
        if plan is None:
            p = self._fill(settings, ns, num)
            if key is not None and np.all(np.isfinite(p)):
                if len(self._plans) >= MAX_PLANS:
                    self._plans.clear()
                self._plans[key] = self._plan(settings, ns, p, num)
            return p
        pots = dict(plan.pots)
        for name in plan.dynamic_pots:
            pots[name] = self._pot(name, settings, num)
        p = plan.base.copy()
        clip = UNCLIPPED_V if settings.unclipped else GLOW_TUBE_V
        for idx, fill, el, eid in plan.slots:
            p[idx] = self._slot(fill, el, eid, pots, plan.errors, clip, num)
        self._check_limits(p, self.patch.source, plan.checks)
        return p

    def _plan(self, settings: Settings, ns: Namespace, p: np.ndarray, num: NumberFn) -> _Plan:
        """Which slots and pots the values of ``settings`` reach, and ``p`` as the base."""
        reach = ns.changed
        dynamic_pots = tuple(name for name, pot in self.patch.pots.items()
                             if name in settings.pots or _reads(pot.setting) & reach)
        els = self.patch.elements
        slots = []
        for idx, fill, eid in self._fillers:
            el = els.get(eid)
            names, pot = self._slot_reads(fill, el)
            if names & reach or (pot is not None and pot in dynamic_pots):
                slots.append((idx, fill, el, eid))
        checks = tuple(dict.fromkeys(eid for _, _, _, eid in slots if eid in self.op_index))
        return _Plan(p.copy(), self.pot_values(settings, ns, num), dynamic_pots, tuple(slots),
                     self.error_values(settings), checks)

    def _check_limits(self, p: np.ndarray, src: str, only: tuple[str, ...] | None = None
                      ) -> None:
        """Each element type's own checks of its values (an integrator's IC inside its
        limiter, a limiter's lo below its hi); ``only`` these elements when given (a check
        reads its own element's slots)."""
        els = self.patch.elements
        for eid in (self.op_index if only is None else only):
            check = TYPES[els[eid].type].check
            if check is not None:
                pb = int(self.ops[self.op_index[eid], K.C_PAR])
                check(eid, lambda slot, pb=pb: float(p[pb + slot]), src)

    def initial_state(self, p: np.ndarray) -> np.ndarray:
        y = np.zeros(self.n_states)
        for eid, s in self.state_index.items():
            y[s] = p[self.ops[self.op_index[eid], K.C_PAR] + K.INT_IC]
        return y

    def channels(self, settings: Settings | None = None) -> dict[str, Channel]:
        ns = self.namespace(settings)
        fv = _roots(ns) if self._chan_kinds is not None else None
        fast = fv is not None
        kinds: dict[str, str] = {}
        out = {}
        for name, ch in self.patch.channels.items():
            own = False
            if fast:
                reads = self._chan_reads.get(name)
                if reads is None:
                    reads = self._chan_reads[name] = frozenset(names_in(str(ch.scale)))
                # a scale that reads no value these settings change is the patch's own
                own = not reads & ns.changed
                if own and name in self._chan_stated:
                    out[name] = self._chan_stated[name]
                    continue
                kind = self._chan_kinds[name]  # type: ignore[index]
                try:
                    raw = float_function(str(ch.scale))(fv)  # type: ignore[arg-type]
                    factor = raw if kind in ("V", "") else raw / _root_factor(kind)
                except (ArithmeticError, ValueError):   # pint's path names the fault
                    factor = channel_factor(ch.scale, ch.unit, ns, self.patch.source, name)
            else:
                parse_unit(ch.unit, source=self.patch.source, field=f"channels.{name}.unit")
                factor = channel_factor(ch.scale, ch.unit, ns, self.patch.source, name)
                q = evaluate(ch.scale, ns.values, source=self.patch.source)
                kinds[name] = "V" if ch.unit == "V" else ("" if q.dimensionless
                                                          else f"{ch.unit}/V")
            factor *= ch.sign
            out[name] = Channel(name, self.signal_index[ch.signal], ch.signal, factor, ch.unit,
                                ch.label)
            if own:
                self._chan_stated[name] = out[name]
        if not fast:
            self._chan_kinds = kinds
        return out


def _topo_order(patch: Patch, algebraic: list[str]) -> list[str]:
    """The algebraic elements in dependency order (depth first, without recursion).

    The order is the one a recursive depth-first visit in element order gives
    (each element's inputs sorted by id); an explicit stack keeps an 8,000-long
    chain of summers from exhausting Python's recursion limit, and the path of
    a loop is only built when a loop is found.
    """
    els = patch.elements
    deps: dict[str, list[str]] = {}
    alg = set(algebraic)
    for eid in algebraic:
        deps[eid] = sorted({ref for _, ref in els[eid].signal_refs() if ref in alg})
    order: list[str] = []
    state: dict[str, int] = {}
    for root in algebraic:
        if state.get(root, 0):
            continue
        state[root] = 1
        stack: list[tuple[str, int]] = [(root, 0)]
        while stack:
            n, k = stack[-1]
            if k < len(deps[n]):
                stack[-1] = (n, k + 1)
                d = deps[n][k]
                st = state.get(d, 0)
                if st == 1:
                    path = [m for m, _ in stack]
                    loop = path[path.index(d):] + [d]
                    raise CompileError(
                        f"algebraic loop {' -> '.join(loop[:12])}"
                        f"{' -> ...' if len(loop) > 12 else ''}: every loop must pass through "
                        "an integrator (an amplifier with a multiplier in its feedback is one "
                        "'divider' element)", source=patch.source, element=d, field="inputs")
                if st == 0:
                    state[d] = 1
                    stack.append((d, 0))
                continue
            stack.pop()
            state[n] = 2
            order.append(n)
    return order


MAX_CONE = 64
"""The longest cone a guard gets; a guard that reads more evaluates the whole network.

Locating a crossing evaluates the guard's cone many times, and in a patch of the
library a cone is a handful of ops (at most 15).  In a long chain each guard's
cone is the whole chain before it, and storing every one would make the sequence
quadratic in the patch (4,000 chained summers took 792 MB); the whole network
gives the same values, so a guard past this size points at it instead.
"""


def evaluation_sequence(ops: np.ndarray, reads: list[list[int]],
                        guards: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sequence ``kernel.evaluate`` runs, and each guard's cone in it.

    The whole network comes first: every integrator's state to its output
    (entries ``-(i+1)``), the algebraic ops in dependency order, then the
    integrators' derivatives.  Then, for each guard, its cone: the part of that
    sequence the guard's value depends on.  Locating a crossing evaluates one
    guard many times on the dense output, and its cone is usually a few ops of
    the whole network.  Guards that read the same signals share a cone, and a
    guard whose cone would be longer than :data:`MAX_CONE` evaluates the whole
    network, so the sequence (and the time to build it) stays linear in the
    patch.  ``reads[i]`` lists the signals op ``i`` reads.  Returns the sequence
    and the guard table with the cone bounds in columns ``G_C0`` and ``G_C1``.
    """
    n_ops = ops.shape[0]
    producer = {int(ops[i, K.C_OUT]): i for i in range(n_ops)}
    is_int = [bool(ops[i, K.C_KIND] == K.OP_INT) for i in range(n_ops)]

    # An upper bound of each op's cone (the ops it reads, transitively, itself included),
    # saturated past MAX_CONE: ops are numbered integrators first, then the algebraic ops
    # in dependency order, so one pass in that order sees every input's bound first.
    bound = [1] * n_ops
    for i in range(n_ops):
        if not is_int[i]:
            b = 1
            for s in reads[i]:
                if s != 0:
                    b += bound[producer[s]]
                    if b > MAX_CONE:
                        break
            bound[i] = min(b, MAX_CONE + 1)

    def cone(need: set[int], derivs: list[int]) -> list[int]:
        # ops are numbered in evaluation order: integrators first, then the algebraic ops
        return ([-(i + 1) for i in sorted(need) if is_int[i]]
                + [i for i in sorted(need) if not is_int[i]] + derivs)

    def close(sigs: list[int]) -> set[int] | None:
        """The ops ``sigs`` depend on, or None when that is more than MAX_CONE."""
        if sum(bound[producer[s]] for s in sigs if s != 0) > MAX_CONE:
            return None
        need: set[int] = set()
        todo = [s for s in sigs if s != 0]
        while todo:
            i = producer[todo.pop()]
            if i not in need:
                need.add(i)
                if not is_int[i]:
                    todo += [s for s in reads[i] if s != 0]
        return need

    ints = [i for i in range(n_ops) if is_int[i]]
    seq = cone(set(range(n_ops)), ints)
    n_full = len(seq)
    gd = np.zeros((guards.shape[0], K.N_GCOLS), dtype=np.int64)
    gd[:, :4] = guards
    # guards that read the same signals share one cone (an amplifier's four limit and
    # lamp guards read its output)
    placed: dict[tuple[tuple[int, ...], tuple[int, ...]], tuple[int, int]] = {}
    for j, (kind, i, f2, _) in enumerate(guards):
        derivs: list[int] = []
        reads_ = GUARDS[int(kind)].reads
        if reads_ == "out":
            sigs = [int(ops[i, K.C_OUT])]
        elif reads_ == "inputs":
            sigs = list(reads[i])
            derivs = [int(i)]
        elif reads_ == "x1":
            sigs = [int(ops[i, K.C_X1])]
        elif reads_ == "x2":
            sigs = [int(ops[i, K.C_X2])]
        elif reads_ == "watched":
            sigs = [int(f2)]
        else:       # "state": the op's state only
            sigs = []
        key = (tuple(sigs), tuple(derivs))
        if key not in placed:
            need = close(sigs)
            if need is None or len(need) + len(derivs) > MAX_CONE:
                placed[key] = (0, n_full)
            else:
                c0 = len(seq)
                seq += cone(need, derivs)
                placed[key] = (c0, len(seq))
        gd[j, K.G_C0], gd[j, K.G_C1] = placed[key]
    return np.array(seq, dtype=np.int64), gd


class Lowering:
    """What an element type's ``lower`` fills for one element: its op row (or relay row).

    An element type's declaration (:mod:`beac.engine.elements`) calls these: ``op``
    sets the op kind and fills the op's named parameter slots, ``set`` writes a
    column of the op row, ``signal``, ``relay``, ``mode`` and ``state`` give the
    indices to put there, ``guard`` adds a guard of the op, and ``relay_row`` is a
    relay's row of the relay table.
    """

    def __init__(self, build: _Build, etype: ElementType, el: ElementSpec, i: int) -> None:
        self._b = build
        self._t = etype
        self.element = el
        self.index = i
        self.row = build.ops[i] if i >= 0 else None

    def _bad(self, msg: str) -> DeclarationError:
        return DeclarationError(f"element type {self._t.name!r} lowering {self.element.id}: "
                                f"{msg}")

    def op(self, kind: int, slots: Mapping[int, Fill] | None) -> None:
        """Make the row an op of ``kind`` whose parameters are ``slots`` (slot -> fill):
        the slots must be 0, 1, ... with none missing, as the kernel reads them."""
        if self.row is None:
            raise self._bad("a relay has no op row (use relay_row)")
        self.row[K.C_KIND] = kind
        if slots:
            if sorted(slots) != list(range(len(slots))):
                raise self._bad(f"parameter slots {sorted(slots)} must be 0..{len(slots) - 1} "
                                "with none missing")
            first = -1
            for slot in range(len(slots)):
                idx = self._b.par(slots[slot], self.element.id)
                first = idx if slot == 0 else first
            self.row[K.C_PAR] = first

    def set(self, column: int, value: int) -> None:
        """Write ``value`` in column ``column`` (``kernel.C_X1``, ...) of the op row."""
        if self.row is None:
            raise self._bad("a relay has no op row")
        self.row[column] = value

    def signal(self, name: str) -> int:
        """The index of signal ``name`` (ground is 0)."""
        return 0 if name == GROUND else self._b.signal_index[name]

    def relay(self, rid: str) -> int:
        """The index of relay ``rid`` in the relay table."""
        return self._b.relay_index[rid]

    def mode(self) -> int:
        """A new mode slot (a comparator's side, a quadrant, a segment)."""
        return self._b.mode()

    def state(self) -> int:
        """A new state of the integration (an integrator's output)."""
        s = len(self._b.state_index)
        self._b.state_index[self.element.id] = s
        return s

    def guard(self, kind: int, field: int = 0) -> None:
        """A guard of kind ``kind`` (``kernel.G_*``) on this op; ``field`` is the guard's
        kind-specific field (an amplifier guard's parameter slot, ``SUM_HI``...)."""
        if kind not in GUARDS:
            raise self._bad(f"unknown guard kind {kind}")
        self._b.guards.append((kind, self.index, field, 0))

    def bound_guards(self, lo: int, hi: int) -> None:
        """The guards of an output held between the parameter slots ``lo`` and ``hi`` (a
        diode limiter or the glow tube): engaging and leaving the upper, then the lower."""
        self.guard(K.G_AMP_HI, hi)
        self.guard(K.G_AMP_LO, lo)

    def relay_row(self, driver: str, sign: int, delay: Fill) -> None:
        """A relay driven by the high-gain amplifier ``driver``: energized while its input
        sum times ``sign`` is positive, ``delay`` seconds after it changes."""
        self._b.relays.append((self._b.op_index[driver], sign, self._b.par(delay,
                                                                         self.element.id)))


@dataclass
class _Build:
    """The tables of a network being compiled."""

    ops: np.ndarray
    signal_index: dict[str, int]
    relay_index: dict[str, int]
    op_index: dict[str, int] = field(default_factory=dict)
    state_index: dict[str, int] = field(default_factory=dict)
    fillers: list[tuple[int, Fill, str]] = field(default_factory=list)
    guards: list[tuple[int, int, int, int]] = field(default_factory=list)
    relays: list[tuple[int, int, int]] = field(default_factory=list)
    n_modes: int = 0

    def par(self, fill: Fill, eid: str) -> int:
        self.fillers.append((len(self.fillers), fill, eid))
        return len(self.fillers) - 1

    def mode(self) -> int:
        self.n_modes += 1
        return self.n_modes - 1


def compile_patch(patch: Patch, *, validate_with: Settings | None = None) -> Network:
    """Compile ``patch``; the default settings are evaluated once to validate it.

    Each element is lowered by its type's declaration (:mod:`beac.engine.elements`):
    the compiler gives it its input rows, and an amplifier its clip mode, overload
    lamp and lamp guards.
    """
    if patch.kind != "patch":
        raise CompileError(f"'{patch.id}' is a part (a sub-circuit with ports "
                           f"{', '.join(patch.ports)}); include it in a patch to run it",
                           source=patch.source)
    els = patch.elements
    for el in els.values():
        if el.type not in TYPES or TYPES[el.type].lower is None:
            raise CompileError(f"cannot compile element type {el.type}", element=el.id)
        for fld, ref in el.signal_refs():
            if ref != GROUND and ref.startswith("$"):
                raise CompileError(f"input reads unbound port '{ref}'", source=patch.source,
                                   element=el.id, field=fld)
    signal_names = ["0"]
    signal_index = {"0": 0}
    for eid, el in els.items():
        if not TYPES[el.type].relay:
            signal_index[eid] = len(signal_names)
            signal_names.append(eid)
    integrators = [e for e, el in els.items() if TYPES[el.type].integrator]
    algebraic = [e for e, el in els.items()
                 if not (TYPES[el.type].integrator or TYPES[el.type].relay)]
    order = integrators + _topo_order(patch, algebraic)

    relay_ids = [e for e, el in els.items() if TYPES[el.type].relay]
    b = _Build(ops=np.full((len(order), K.N_COLS), -1, dtype=np.int64),
               signal_index=signal_index, relay_index={r: i for i, r in enumerate(relay_ids)})
    args_rows: list[tuple[int, int]] = []
    lamp_index: dict[str, int] = {}

    for i, eid in enumerate(order):
        el = els[eid]
        t = TYPES[el.type]
        row = b.ops[i]
        b.op_index[eid] = i
        row[K.C_OUT] = signal_index[eid]
        a0 = len(args_rows)
        for j, inp in enumerate(el.fields.get("inputs", [])):
            args_rows.append((signal_index[inp.source] if inp.source != GROUND else 0,
                              b.par(Fill("gain", str(j)), eid)))
        row[K.C_A0] = a0
        row[K.C_A1] = len(args_rows)
        if t.amplifier:
            row[K.C_MODE] = b.mode()
            row[K.C_LAMP] = len(lamp_index)
            lamp_index[eid] = len(lamp_index)
        assert t.lower is not None
        t.lower(Lowering(b, t, el, i), el)
        if row[K.C_KIND] < 0:
            raise DeclarationError(f"element type {t.name!r}: its lowering set no op kind "
                                   "(call b.op(...))")
        if t.amplifier:
            b.guards += [(K.G_LAMP_HI, i, 0, 0), (K.G_LAMP_LO, i, 0, 0)]

    for rid in relay_ids:
        t = TYPES[els[rid].type]
        assert t.lower is not None
        t.lower(Lowering(b, t, els[rid], -1), els[rid])
    relays = np.array(b.relays, dtype=np.int64).reshape(-1, 3)
    watch_index = {}
    for name, s in patch.watch.items():
        slot = b.mode()
        watch_index[name] = len(b.guards)
        b.guards.append((K.G_WATCH, -1, signal_index[s], slot))

    reads = [[0 if ref == GROUND else signal_index[ref] for _, ref in els[eid].signal_refs()]
             for eid in order]
    seq, gd = evaluation_sequence(b.ops, reads,
                                  np.array(b.guards, dtype=np.int64).reshape(-1, 4))
    net = Network(
        patch=patch, ops=b.ops, args=np.array(args_rows, dtype=np.int64).reshape(-1, 2),
        seq=seq, guards=gd,
        relays=relays, n_params=len(b.fillers), n_modes=max(b.n_modes, 1),
        n_lamps=len(lamp_index), n_states=len(b.state_index), signal_names=signal_names,
        signal_index=signal_index, op_index=b.op_index, state_index=b.state_index,
        lamp_index=lamp_index, relay_index=b.relay_index, watch_index=watch_index,
        _fillers=b.fillers)
    # evaluate once: every expression, unit and pot range is checked now
    net.build_params(validate_with)
    net.channels(validate_with)
    return net


def parse_assignments(items: Mapping[str, Any], net: Network) -> Settings:
    """Sort ``NAME=VALUE`` settings into pots, parameters and hardware errors.

    ``P14.1=0.654`` is a pot; ``fuel_energy=44000 ft*lbf`` a parameter;
    ``M2.gain_pn=0.01`` or ``M2.errors=on`` a hardware error; ``errors=on``
    switches every element's errors; ``unclipped=on`` takes the glow tubes out
    (ideal amplifiers, see :class:`Settings`).
    """
    s = Settings()
    els = net.patch.elements
    for name, value in items.items():
        if name in net.patch.pots:
            s.pots[name] = _float(value, name)
        elif name in net.patch.parameters or name in net.patch.scale:
            s.params[name] = value
        elif name == "errors":
            s.all_errors = _onoff(value, name)
        elif name == "unclipped":
            s.unclipped = _onoff(value, name)
        elif "." in name and name.rsplit(".", 1)[0] in els:
            eid, fld = name.rsplit(".", 1)
            if fld in ("errors", "enabled"):
                s.errors.setdefault(eid, {})["enabled"] = _onoff(value, name)
            else:
                s.errors.setdefault(eid, {})[fld] = _float(value, name)
        else:
            hint = []
            if net.patch.pots:
                hint.append("pots " + listing(net.patch.pots, 8))
            if net.patch.parameters:
                hint.append("parameters " + listing(net.patch.parameters, 8))
            raise SettingError(f"{shown(name)} is not a pot, parameter or hardware error of "
                               f"'{net.patch.id}' ({'; '.join(hint) or 'it has none'})",
                               field=name)
    return s


def _float(value: Any, name: str) -> float:
    if isinstance(value, bool):
        raise SettingError("expected a number", field=name)
    if isinstance(value, int | float):
        return finite_float(value, error=SettingError, field=name)
    if isinstance(value, str) and len(value) > 60:
        raise SettingError(f"expected a number, got {shown(value)}", field=name)
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise SettingError(f"expected a number, got {shown(value)}", field=name) from None
    if not math.isfinite(v):
        raise SettingError(f"{v} is not a finite number", field=name)
    return v


def _onoff(value: Any, name: str) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, int) and value in (0, 1):
        return bool(value)
    text = str(value).strip().lower() if isinstance(value, str | float) else ""
    if text in ("on", "true", "1", "yes"):
        return True
    if text in ("off", "false", "0", "no"):
        return False
    raise SettingError(f"expected on or off, got {shown(value)}", field=name)


__all__ = ["Network", "Settings", "Channel", "compile_patch", "parse_assignments", "to_float"]
