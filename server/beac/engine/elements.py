"""The BEAC's computing elements: each type declared in one place.

This module is the registry of element types.  One :class:`ElementType` says
everything about a type: its fields (and which of them are signal references,
element references or pots), its hardware errors with their documented
defaults, the checks on its values, and its *lowering*: the op row of the
compiled kernel it becomes, what goes in each of that op's named parameter
slots (``kernel.SUM_HI``, ``kernel.MUL_COEF``, ...) and the guards it needs.
:mod:`beac.engine.patch` reads and validates a patch from these declarations,
:mod:`beac.engine.compile` lowers it with them, and the arithmetic itself lives
in :mod:`beac.engine.kernel` (compiled).  ``docs/adding-an-element.md`` shows how
to add a type: a *composite* (built of the existing elements, declared here or
in a module of its own with :func:`register`) or a new kernel op.

Conventions (Appendix II of the thesis):

* every amplifier inverts: a summer gives ``-sum(g_i a_i e_i)``, an integrator
  ``-int(sum(g_i a_i e_i)) dt + E0``; ``g_i`` is the resistor ratio
  ``R_f/R_i`` (summer) or ``1/(R_i C_f)`` in 1/s of computer time
  (integrator), ``a_i`` the setting of the pot in front of input ``i``;
* a pot gives ``a e`` with ``0 <= a <= 1``;
* the Boeing multiplier gives ``+e1 e2/50``, the Donner ``-e1 e2/100``;
* the linear range of an amplifier is +-50 V; the glow tube shorts the output
  at about 51 V (Appendix VI).  Past 50 V the overload lamp lights and stays
  lit (with the computer time it first lit) until RESET; the output clips at
  51 V.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

from . import kernel as K
from .errors import BeacError, PatchError, a_type, finite_float, shown
from .units import NUMBER

if TYPE_CHECKING:
    from .compile import Lowering
    from .patch import ElementSpec

LINEAR_RANGE_V = 50.0
"""BEAC amplifiers are linear to 50 V (Appendix VI)."""

GLOW_TUBE_V = 51.0
"""A glow tube shorts an amplifier's output at about 51 V (Appendix VI)."""


# -- fields ---------------------------------------------------------------------------
FIELD_KINDS = {
    "inputs": "a list of inputs: signal names or {from = ..., gain = ..., pot = ...}",
    "signal": "a signal: an element id, \"0\" (ground) or $port inside a part",
    "element": "the id of another element of this patch (of the types in 'of')",
    "pot": "a pot name declared under [pots]",
    "volts": "a number or an expression, in volts",
    "number": "a dimensionless number or expression",
    "limit": "a diode limiter {lo = ..., hi = ...} in volts",
    "reset": "an IC relay {relay = \"R1\", when = \"energized\"|\"released\"}",
    "choice": "one of the strings in 'choices'",
    "points": "breakpoints [[x, y], ...]: x in volts, y a number or expression (volts)",
    "text": "free text",
}
"""What each kind of field holds; :mod:`beac.engine.patch` reads and checks each kind."""


@dataclass(frozen=True)
class Field:
    """One field an element's table may have."""

    name: str
    kind: str
    required: bool = False
    of: tuple[str, ...] = ()
    """For an ``element`` field: the element types it may name."""
    choices: tuple[str, ...] = ()
    """For a ``choice`` field: the strings it may be."""
    hint: str = ""
    """For an ``element`` field: the message when it names another type ({ref} is the id)."""


@dataclass(frozen=True)
class ErrorField:
    """One hardware error of an element: its meaning, unit and default."""

    name: str
    unit: str
    default: float
    meaning: str
    minimum: float | None = None
    """The smallest value it may have (None: any finite number)."""


class Fill(NamedTuple):
    """What the compiler puts in one parameter slot (see :meth:`Network.build_params`)."""

    kind: str
    field: str | None = None
    value: float = 0.0


def volts(name: str) -> Fill:
    """The element's field ``name`` in volts (0 V when the field is absent)."""
    return Fill("volts", name)


def number(name: str) -> Fill:
    """The element's dimensionless field ``name`` (0 when the field is absent)."""
    return Fill("number", name)


def error(name: str) -> Fill:
    """The hardware error ``name`` in force (0 while the element's errors are off)."""
    return Fill("error", name)


def const(value: float) -> Fill:
    """A constant of the element type."""
    return Fill("const", None, float(value))


def pot_setting(pot: str) -> Fill:
    """The setting of pot ``pot`` (0..1)."""
    return Fill("pot", pot)


def limit_lo() -> Fill:
    """The diode limiter's lower bound (field ``limit.lo``), never below the glow tube."""
    return Fill("limit_lo")


def limit_hi() -> Fill:
    """The diode limiter's upper bound (field ``limit.hi``), never above the glow tube."""
    return Fill("limit_hi")


def clip_lo() -> Fill:
    """The glow tube's lower clip (-51 V, or none in the unclipped mode)."""
    return Fill("clip_lo")


def clip_hi() -> Fill:
    """The glow tube's upper clip (+51 V, or none in the unclipped mode)."""
    return Fill("clip_hi")


def point(j: int) -> Fill:
    """Value ``j`` of the breakpoints: the ``n`` x first, then the ``n`` y (volts)."""
    return Fill("point", str(j))


FILL_KINDS = ("gain", "pot", "volts", "number", "limit_lo", "limit_hi", "error", "clip_lo",
              "clip_hi", "const", "point")


# -- guards -----------------------------------------------------------------------------
@dataclass(frozen=True)
class GuardKind:
    """A kind of guard of the kernel: its event's name and the signals its value reads.

    ``reads`` is what the guard's cone (:func:`compile.evaluation_sequence`) starts
    from: ``out`` the op's raw output, ``inputs`` the op's inputs (and its
    derivative), ``x1``/``x2`` the signal in that column of the op row, ``watched``
    the watched signal, ``state`` nothing but the op's state.
    """

    code: int
    name: str
    event: str | None
    reads: str


GUARDS: dict[int, GuardKind] = {g.code: g for g in (
    GuardKind(K.G_AMP_HI, "amp_hi", "limit_hi", "out"),
    GuardKind(K.G_AMP_LO, "amp_lo", "limit_lo", "out"),
    GuardKind(K.G_LAMP_HI, "lamp_hi", "overload", "out"),
    GuardKind(K.G_LAMP_LO, "lamp_lo", "overload", "out"),
    GuardKind(K.G_INT_HI, "int_hi", "limit_hi", "state"),
    GuardKind(K.G_INT_LO, "int_lo", "limit_lo", "state"),
    GuardKind(K.G_INT_REL, "int_release", "limit_release", "inputs"),
    GuardKind(K.G_CMP, "comparator", "comparator", "out"),
    GuardKind(K.G_QX, "quadrant_x", None, "x1"),
    GuardKind(K.G_QY, "quadrant_y", None, "x2"),
    GuardKind(K.G_FG_LO, "segment_lo", None, "x1"),
    GuardKind(K.G_FG_HI, "segment_hi", None, "x1"),
    GuardKind(K.G_DIV, "divisor", "divisor", "out"),
    GuardKind(K.G_WATCH, "watch", "watch", "watched"),
)}
"""Every guard kind of the kernel (``kernel.G_*``), by code."""

EVENT_NAMES: dict[int, str] = {
    **{g.code: g.event for g in GUARDS.values() if g.event is not None},
    K.G_RELAY: "relay", K.G_LAMP_END: "overload_end",
}
"""Event kinds by the kernel's code.  ``overload`` is an output leaving the linear range
(value +1 above +50 V, -1 below -50 V), at every excursion, not only when the lamp first
lights; ``overload_end`` is its return inside +-50 V."""


# -- element types ---------------------------------------------------------------------
Lower = Callable[["Lowering", "ElementSpec"], None]
"""Fills the op row of one element: ``lower(b, el)`` (see :class:`compile.Lowering`)."""
Expand = Callable[[str, Mapping[str, Any]], dict[str, dict[str, Any]]]
"""A composite: ``expand(id, fields)`` gives the tables of the elements it is made of."""
CheckValues = Callable[[str, Callable[[int], float], str], None]
"""``check(id, slot_value, source)``: raises a PatchError when the values do not fit."""


class DeclarationError(BeacError, ValueError):
    """An element type's declaration is wrong (a programming error, not a user's)."""


@dataclass(frozen=True)
class ElementType:
    """Everything about one element type (see ``docs/adding-an-element.md``).

    An element is either lowered onto one op row of the kernel (``lower``) or made
    of other elements (``expand``).  ``amplifier`` gives it a clip mode and an
    overload lamp (with their guards); ``integrator`` puts it first in the
    evaluation order (its output is its state); ``relay`` makes it a relay (no
    signal; a row of the relay table).  ``check`` vets the values of its
    parameter slots every time a parameter vector is built.
    """

    name: str
    fields: tuple[Field, ...]
    description: str
    amplifier: bool = False
    errors: tuple[ErrorField, ...] = ()
    lower: Lower | None = None
    expand: Expand | None = None
    check: CheckValues | None = None
    integrator: bool = False
    relay: bool = False

    @property
    def required(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields if f.required)

    @property
    def optional(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields if not f.required)

    def field(self, name: str) -> Field | None:
        return next((f for f in self.fields if f.name == name), None)

    def signal_fields(self) -> tuple[str, ...]:
        """The fields that read a signal (``inputs`` first)."""
        return tuple(f.name for f in sorted(self.fields, key=lambda f: f.kind != "inputs")
                     if f.kind in ("inputs", "signal"))


TYPES: dict[str, ElementType] = {}
"""Every element type a patch may use, by name."""

_TYPE_NAME = re.compile(r"^[a-z][a-z0-9_]{0,39}$")
_FIELD_NAME = re.compile(r"^[a-z][a-z0-9_]{0,39}$")


def register(etype: ElementType, *, replace: bool = False) -> ElementType:
    """Add ``etype`` to :data:`TYPES` after checking its declaration.

    A ``meaning`` field (free text) is added when the type does not declare one.
    Raises :class:`DeclarationError` saying what to fix.
    """
    def bad(msg: str) -> DeclarationError:
        return DeclarationError(f"element type {etype.name!r}: {msg}")

    if not isinstance(etype, ElementType):
        raise DeclarationError(f"register() takes an ElementType, got {type(etype).__name__}")
    if not isinstance(etype.name, str) or not _TYPE_NAME.match(etype.name):
        raise DeclarationError(f"element type name {etype.name!r} must be lower case letters, "
                               "digits and _ (at most 40), starting with a letter")
    if etype.name in TYPES and not replace:
        raise bad("already registered (pass replace=True to redefine it)")
    if not isinstance(etype.description, str) or not etype.description.strip():
        raise bad("needs a description (what it computes, with its equation)")
    if (etype.lower is None) == (etype.expand is None):
        raise bad("give exactly one of 'lower' (onto an op row of the kernel) or 'expand' "
                  "(made of other elements)")
    if etype.expand is not None and (etype.amplifier or etype.errors or etype.integrator
                                     or etype.relay or etype.check):
        raise bad("a composite ('expand') takes its amplifiers, errors and checks from the "
                  "elements it is made of")
    seen: set[str] = set()
    for f in etype.fields:
        if not isinstance(f, Field):
            raise bad(f"fields must be Field(...) declarations, got {f!r}")
        if not _FIELD_NAME.match(f.name) or f.name == "type":
            raise bad(f"field name {f.name!r} must be lower case letters, digits and _ "
                      "(and not 'type')")
        if f.name in seen:
            raise bad(f"field {f.name!r} is declared twice")
        seen.add(f.name)
        if f.kind not in FIELD_KINDS:
            raise bad(f"field {f.name!r} has unknown kind {f.kind!r} (kinds: "
                      f"{', '.join(FIELD_KINDS)})")
        if f.kind == "inputs" and f.name != "inputs":
            raise bad(f"an 'inputs' field must be named 'inputs', not {f.name!r}")
        if f.kind == "element" and not f.of:
            raise bad(f"element field {f.name!r} needs 'of' (the types it may name)")
        if f.kind == "choice" and not (f.choices and all(isinstance(c, str) for c in f.choices)):
            raise bad(f"choice field {f.name!r} needs 'choices' (a tuple of strings)")
    errs: set[str] = set()
    for e in etype.errors:
        if e.name in errs or e.name == "enabled":
            raise bad(f"hardware error {e.name!r} is declared twice or is named 'enabled'")
        errs.add(e.name)
        if not isinstance(e.default, int | float) or not math.isfinite(e.default):
            raise bad(f"hardware error {e.name!r} needs a finite default")
    if "meaning" not in seen:
        object.__setattr__(etype, "fields", (*etype.fields, Field("meaning", "text")))
    TYPES[etype.name] = etype
    return etype


def unregister(name: str) -> None:
    """Remove the element type ``name`` (a test's toy element)."""
    TYPES.pop(name, None)


def input_tables(inputs: Any) -> list[dict[str, Any]]:
    """A composite's ``inputs`` (as the patch read them) as the tables of an element it
    expands to: ``[{from = ..., gain = ..., pot = ...}, ...]``."""
    return [{"from": i.source, "gain": i.gain, **({"pot": i.pot} if i.pot else {})}
            for i in inputs]


_CONSTANT = re.compile(rf"\s*[-+]?{NUMBER}\s*")


def constant(value: Any) -> float | None:
    """A ``number`` or ``volts`` field's value when it is a constant: a number, or a string
    that is one (``"-3"``, ``"2.5e3"``); None for an expression, whose value is known only
    when the patch is compiled.  For an ``expand`` that refuses a value its elements would
    accept (see docs/adding-an-element.md)."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, str) and _CONSTANT.fullmatch(value):
        return float(value)
    return None


def error_fields(type_name: str) -> dict[str, ErrorField]:
    return {e.name: e for e in TYPES[type_name].errors}


def check_errors(type_name: str, errs: Mapping[str, Any], *, error: type[BeacError],
                 element: str, field_prefix: str, source: str | None = None) -> None:
    """Validate hardware errors given for an element of type ``type_name``.

    The one check of a patch's ``[errors.ID]`` table and of a run's settings:
    ``enabled`` is true or false, every other key is one of the type's
    hardware errors and a finite number not below its minimum.  Raises ``error``
    naming ``field_prefix.KEY``.
    """
    known = error_fields(type_name)
    kw = {"element": element, **({"source": source} if source is not None else {})}
    for k, v in errs.items():
        fld = f"{field_prefix}.{k}"
        if k == "enabled":
            if not isinstance(v, bool):
                raise error("enabled must be on or off (true or false)", field=fld, **kw)
            continue
        if k not in known:
            raise error(f"{a_type(type_name)} has no hardware error {shown(k)} (it has: "
                        f"{', '.join(known) or 'none'})", field=fld, **kw)
        x = finite_float(v, error=error, what="a finite number", field=fld, **kw)
        lo = known[k].minimum
        if lo is not None and x < lo:
            raise error(f"{a_type(type_name)}'s {k} cannot be below {lo:g} {known[k].unit}",
                        field=fld, **kw)


# -- the BEAC's elements -----------------------------------------------------------------
_OFFSET = ErrorField(
    "offset", "V", 0.002,
    "output offset of the operational amplifier (an unbalanced amplifier; the BEAC's "
    "automatic balancing keeps it to millivolts)")

MULTIPLIER_ERRORS = (
    ErrorField("gain_pp", "1", 0.0,
               "relative gain error when both inputs are positive"),
    ErrorField("gain_pn", "1", 0.01,
               "relative gain error when x > 0 and y < 0: the default 1 % makes "
               "P*zdot differ from -P*(-zdot), the maladjustment of Fig. 22 (section 11)"),
    ErrorField("gain_np", "1", 0.01,
               "relative gain error when x < 0 and y > 0 (the same maladjustment seen "
               "from the other input)"),
    ErrorField("gain_nn", "1", 0.0,
               "relative gain error when both inputs are negative"),
    ErrorField("offset", "V", 0.0,
               "output offset of the multiplier (zero-product error)"),
)

MULT_COEF = {"boeing": 1.0 / 50.0, "donner": -1.0 / 100.0}
"""Appendix II items 5 and 6."""
DIV_SCALE = {"donner": 100.0, "boeing": 100.0}
"""Appendix II item 8: the Donner divider gives -100 (a1 R1/R2) e1/e2."""

_INPUTS = Field("inputs", "inputs", required=True)
_LIMIT = Field("limit", "limit")


def _lower_reference(b: Lowering, el: ElementSpec) -> None:
    """``e = E`` (field ``volts``): the +-50 V supplies, or any constant."""
    b.op(K.OP_REF, {K.REF_VOLTS: volts("volts")})


def _lower_pot(b: Lowering, el: ElementSpec) -> None:
    """``e = a e_in`` with ``0 <= a <= 1`` the pot's setting (Appendix II item 1)."""
    b.op(K.OP_POT, {K.POT_SETTING: pot_setting(el.fields["pot"])})
    b.set(K.C_X1, b.signal(el.fields["from"]))


def _lower_switch(b: Lowering, el: ElementSpec) -> None:
    """``e = e_energized`` while the relay is energized, else ``e_released`` (Fig. 25)."""
    f = el.fields
    b.op(K.OP_SW, None)
    b.set(K.C_X1, b.relay(f["relay"]))
    b.set(K.C_X2, b.signal(f["energized"]))
    b.set(K.C_X3, b.signal(f["released"]))


def _lower_summer(b: Lowering, el: ElementSpec) -> None:
    """``e = -sum(g_i a_i e_i) + offset``, held in ``[lo, hi]`` by the diode limiter."""
    b.op(K.OP_SUM, {K.SUM_OFFSET: error("offset"), K.SUM_LO: limit_lo(), K.SUM_HI: limit_hi()})
    b.bound_guards(K.SUM_LO, K.SUM_HI)


def _check_summer(eid: str, val: Callable[[int], float], src: str) -> None:
    if val(K.SUM_LO) >= val(K.SUM_HI):
        raise PatchError("limit lo must be below hi", source=src, element=eid, field="limit")


def _lower_integrator(b: Lowering, el: ElementSpec) -> None:
    """``de/dt = -sum(g_i a_i e_i) + drift``, ``e(0) = IC``.

    The limiter stops it at ``lo`` or ``hi`` until the input reverses (Fig. 18);
    the IC relay (``reset``) holds it at its IC while the relay is as ``when`` says
    (Fig. 9, section 13).
    """
    f = el.fields
    b.set(K.C_STATE, b.state())
    b.op(K.OP_INT, {K.INT_IC: volts("ic"), K.INT_DRIFT: error("drift"), K.INT_LO: limit_lo(),
                    K.INT_HI: limit_hi()})
    if "reset" in f:
        b.set(K.C_X1, b.relay(f["reset"]["relay"]))
        b.set(K.C_X2, 1 if f["reset"]["when"] == "energized" else 0)
    b.guard(K.G_INT_HI)
    b.guard(K.G_INT_LO)
    b.guard(K.G_INT_REL)


def _check_integrator(eid: str, val: Callable[[int], float], src: str) -> None:
    lo, hi, ic = val(K.INT_LO), val(K.INT_HI), val(K.INT_IC)
    if lo >= hi:
        raise PatchError(f"limit lo ({lo:g} V) must be below hi ({hi:g} V)",
                         source=src, element=eid, field="limit")
    if not lo <= ic <= hi:
        where = ("the glow tubes' clip" if (lo, hi) == (-GLOW_TUBE_V, GLOW_TUBE_V)
                 else "the limiter")
        raise PatchError(f"initial condition {ic:g} V lies outside {where} "
                         f"[{lo:g}, {hi:g}] V", source=src, element=eid, field="ic")


def _lower_highgain(b: Lowering, el: ElementSpec) -> None:
    """``e = -linear u - a`` when ``u > 0``, ``-linear u + b`` when ``u < 0`` (Figs. 23, 25).

    ``u = sum(g_i a_i e_i)``; its sign is the comparator mode that drives relays.
    """
    f = el.fields
    b.op(K.OP_HG, {K.HG_LINEAR: number("linear"),
                   K.HG_A: volts("a") if "a" in f else const(50.0),
                   K.HG_B: volts("b") if "b" in f else const(50.0),
                   K.HG_OFFSET: error("offset"), K.HG_LO: clip_lo(), K.HG_HI: clip_hi()})
    b.set(K.C_X1, b.mode())
    b.guard(K.G_CMP)
    b.bound_guards(K.HG_LO, K.HG_HI)


def _lower_multiplier(b: Lowering, el: ElementSpec) -> None:
    """``e = c x y (1 + gain_q) + offset``: ``c = +1/50`` (Boeing) or ``-1/100`` (Donner).

    ``gain_q`` is the gain error of the quadrant ``(x, y)`` is in (Appendix II
    items 5, 6; Fig. 22).
    """
    f = el.fields
    b.op(K.OP_MUL, {K.MUL_COEF: const(MULT_COEF[f.get("kind", "boeing")]),
                    K.MUL_OFFSET: error("offset"),
                    # quadrant order: bit 0 set when x < 0, bit 1 when y < 0
                    K.MUL_GAIN: error("gain_pp"), K.MUL_GAIN + 1: error("gain_np"),
                    K.MUL_GAIN + 2: error("gain_pn"), K.MUL_GAIN + 3: error("gain_nn"),
                    K.MUL_LO: clip_lo(), K.MUL_HI: clip_hi()})
    b.set(K.C_X1, b.signal(f["x"]))
    b.set(K.C_X2, b.signal(f["y"]))
    b.set(K.C_X3, b.mode())
    b.bound_guards(K.MUL_LO, K.MUL_HI)
    b.guard(K.G_QX)
    b.guard(K.G_QY)


def _lower_divider(b: Lowering, el: ElementSpec) -> None:
    """``e = -scale u / divisor + offset``, ``u = sum(g_i a_i e_i)`` (Appendix II item 8).

    The run halts when the divisor reaches zero (its loop turns unstable, Fig. 9
    note 4).
    """
    f = el.fields
    b.op(K.OP_DIV, {K.DIV_SCALE: number("scale") if "scale" in f
                    else const(DIV_SCALE[f.get("kind", "donner")]),
                    K.DIV_OFFSET: error("offset"), K.DIV_LO: clip_lo(), K.DIV_HI: clip_hi()})
    b.set(K.C_X1, b.signal(f["divisor"]))
    b.bound_guards(K.DIV_LO, K.DIV_HI)
    b.guard(K.G_DIV)


def _lower_funcgen(b: Lowering, el: ElementSpec) -> None:
    """``e = y_k + (y_{k+1} - y_k) (x - x_k)/(x_{k+1} - x_k)`` on segment ``k``.

    Piecewise linear through the breakpoints, extended linearly past the end
    points (a diode function generator).
    """
    f = el.fields
    npt = len(f["points"])
    b.op(K.OP_FG, {K.FG_LO: clip_lo(), K.FG_HI: clip_hi(),
                   **{K.FG_POINTS + j: point(j) for j in range(2 * npt)}})
    b.set(K.C_X1, b.signal(f["from"]))
    b.set(K.C_X2, npt)
    b.set(K.C_X3, b.mode())
    b.bound_guards(K.FG_LO, K.FG_HI)
    b.guard(K.G_FG_LO)
    b.guard(K.G_FG_HI)


def _lower_relay(b: Lowering, el: ElementSpec) -> None:
    """Energized while the driver's input sum ``u`` is positive (``when = "positive"``)
    or negative, ``delay`` seconds after it changes sign (Fig. 25)."""
    f = el.fields
    b.relay_row(f["driver"], 1 if f.get("when", "positive") == "positive" else -1,
                error("delay"))


for _t in (
    ElementType(
        "reference", (Field("volts", "volts", required=True),),
        "a reference voltage source (the BEAC's +-50 V supplies, or any constant)",
        lower=_lower_reference),
    ElementType(
        "pot", (Field("from", "signal", required=True), Field("pot", "pot", required=True)),
        "a coefficient potentiometer on a signal: output = a * input, 0 <= a <= 1",
        lower=_lower_pot),
    ElementType(
        "summer", (_INPUTS, _LIMIT),
        "operational amplifier as inverting summer; an optional diode limiter "
        "clamps its output between limit.lo and limit.hi (volts)",
        amplifier=True, errors=(_OFFSET,), lower=_lower_summer, check=_check_summer),
    ElementType(
        "integrator", (_INPUTS, Field("ic", "volts"), _LIMIT,
                       Field("reset", "reset")),
        "operational amplifier as summing integrator with initial condition 'ic' "
        "(volts); an optional diode limiter stops the integration at limit.lo or "
        "limit.hi and resumes it the instant the input reverses (Fig. 18); an "
        "optional IC relay ('reset') holds it at its IC while a relay is energized "
        "or released (Fig. 9, section 13)",
        amplifier=True,
        errors=(ErrorField("drift", "V/s", 1e-4,
                           "integrator drift in volts per second of computer time (grid "
                           "current and capacitor leakage, without the automatic "
                           "balancing)"),),
        lower=_lower_integrator, check=_check_integrator, integrator=True),
    ElementType(
        "highgain", (_INPUTS, Field("a", "volts"), Field("b", "volts"),
                     Field("linear", "number")),
        "high-gain amplifier with diode feedback (Appendix II item 4; Figs. 23, 25): "
        "output = -linear*u - a when u > 0 and -linear*u + b when u < 0, where u is "
        "the weighted sum of its inputs; it drives relays and forms Coulomb friction",
        amplifier=True, errors=(_OFFSET,), lower=_lower_highgain),
    ElementType(
        "multiplier", (Field("x", "signal", required=True), Field("y", "signal", required=True),
                       Field("kind", "choice", choices=tuple(MULT_COEF))),
        "electronic multiplier: Boeing gives +x*y/50, Donner -x*y/100 (Appendix II "
        "items 5, 6)", amplifier=True, errors=MULTIPLIER_ERRORS, lower=_lower_multiplier),
    ElementType(
        "divider", (_INPUTS, Field("divisor", "signal", required=True),
                    Field("kind", "choice", choices=tuple(DIV_SCALE)),
                    Field("scale", "number")),
        "an amplifier with a multiplier in its feedback divides its input sum by the "
        "divisor (Appendix II item 8): output = -scale*u/divisor (Donner: scale=100); "
        "the divisor must stay negative or the loop turns unstable (Fig. 9 note 4)",
        amplifier=True, errors=(_OFFSET,), lower=_lower_divider),
    ElementType(
        "switch", (Field("relay", "element", required=True, of=("relay",)),
                   Field("energized", "signal", required=True),
                   Field("released", "signal", required=True)),
        "a relay contact: passes 'energized' while the relay is energized and "
        "'released' otherwise (use \"0\" for an open contact)", lower=_lower_switch),
    ElementType(
        "relay", (Field("driver", "element", required=True, of=("highgain",),
                        hint="a relay is driven by a high-gain amplifier (Fig. 25); {ref} "
                             "is not one"),
                  Field("when", "choice", choices=("positive", "negative"))),
        "a relay driven by a high-gain amplifier (Fig. 25): energized while the "
        "driver's input sum is positive (when='positive') or negative",
        errors=(ErrorField("delay", "s", 0.005,
                           "pull-in and drop-out delay of the relay, seconds of computer time",
                           minimum=0.0),),
        lower=_lower_relay, relay=True),
    ElementType(
        "funcgen", (Field("from", "signal", required=True),
                    Field("points", "points", required=True)),
        "diode function generator: a piecewise-linear function of its input with "
        "breakpoints in volts (points = [[x, y], ...]); extended linearly past the "
        "end points", amplifier=True, lower=_lower_funcgen),
):
    register(_t)
del _t
