"""Physical quantities at the edges of the engine: read by this module, pint as the registry.

Inside the engine everything is volts and computer seconds; patches state
physical data with units ("2080 lb", "64.5 psi") and scale factors as
physical units per volt ("30 psi/V").  One shared registry is used so that
quantities from different patches combine.

No user text reaches pint's own parser: pint evaluates integer powers
(``9**9**9 slug`` holds the process for minutes) and caches every string it
has parsed.  :func:`parse_quantity` and :func:`parse_unit` tokenise the text
here (numbers, unit names, ``* / ** ^ + -``, parentheses, a space or nothing
between two factors as multiplication), evaluate it with the walker of
:mod:`.expressions` (bounded exponents, finite magnitudes) and ask the registry
about one unit name at a time.
"""

from __future__ import annotations

import ast
import difflib
import re
from functools import lru_cache
from typing import Any

import pint

from .errors import UnitError, finite_float, shown

ureg = pint.UnitRegistry(autoconvert_offset_to_baseunit=True)
ureg.define("psia = psi")
ureg.define("psfa = lbf / foot ** 2")
ureg.define("psf = lbf / foot ** 2")
Q_ = ureg.Quantity

MAX_TEXT = 200
"""The longest quantity or unit text read."""
MAX_NUMBER_CHARS = 40
"""The longest number literal (``1.5e-3``) in a quantity."""
MAX_NAME_CHARS = 40
"""The longest unit name."""
MAX_TOKENS = 80
"""The most numbers, names and operators in one quantity."""

NUMBER = r"(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
"""A number literal without its sign (``2``, ``1.5``, ``.5``, ``1e-3``), as a regular
expression: the one pattern of a number wherever patch text is read."""

_TOKEN = re.compile(rf"""
    (?P<space>\s+)
  | (?P<number>{NUMBER})
  | (?P<sup>⁻?[⁰¹²³⁴⁵⁶⁷⁸⁹]+)
  | (?P<name>(?![⁰¹²³⁴⁵⁶⁷⁸⁹⁻])[^\W\d](?:(?![⁰¹²³⁴⁵⁶⁷⁸⁹])\w)*)
  | (?P<op>\*\*|[*/^()+-])
  | (?P<other>.)
""", re.VERBOSE)
_SUPERSCRIPT = str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹⁻", "0123456789-")
_POWER_WORDS_BEFORE = {"square": "2", "sq": "2", "cubic": "3"}
_POWER_WORDS_AFTER = {"squared": "2", "cubed": "3"}


def _tokens(text: str, fail: Any) -> list[tuple[str, str]]:
    """(kind, text) pairs: 'number', 'name', 'op'; pint's spellings normalised."""
    # as pint reads them: thousands separators, the middle dot, the degree sign, "per"
    text = text.replace(",", "").replace("·", "*").replace("°", "degree")
    out: list[tuple[str, str]] = []
    for m in _TOKEN.finditer(text):
        kind = m.lastgroup or "other"
        tok = m.group()
        if kind == "space":
            continue
        if kind == "other":
            raise fail(f"unexpected character {shown(tok)}")
        if kind == "number" and len(tok) > MAX_NUMBER_CHARS:
            raise fail(f"a number longer than {MAX_NUMBER_CHARS} characters "
                       f"({shown(tok, 20)})")
        if kind == "name" and len(tok) > MAX_NAME_CHARS:
            raise fail(f"a unit name longer than {MAX_NAME_CHARS} characters "
                       f"({shown(tok, 20)})")
        if kind == "sup":
            out += [("op", "**"), ("number", tok.translate(_SUPERSCRIPT))]
            if out[-1][1].startswith("-"):
                out[-1:] = [("op", "-"), ("number", out[-1][1][1:])]
            continue
        if kind == "op" and tok == "^":
            tok = "**"
        if kind == "name" and tok == "per":
            kind, tok = "op", "/"
        out.append((kind, tok))
        if len(out) > MAX_TOKENS:
            raise fail(f"more than {MAX_TOKENS} numbers, names and operators")
    # "square foot", "cubic inch", "foot squared": powers as pint spells them in words
    words: list[tuple[str, str]] = []
    i = 0
    while i < len(out):
        kind, tok = out[i]
        nxt = out[i + 1] if i + 1 < len(out) else None
        if kind == "name" and tok in _POWER_WORDS_BEFORE and nxt and nxt[0] == "name":
            words += [nxt, ("op", "**"), ("number", _POWER_WORDS_BEFORE[tok])]
            i += 2
            continue
        if kind == "name" and tok in _POWER_WORDS_AFTER and words and words[-1][0] == "name":
            words += [("op", "**"), ("number", _POWER_WORDS_AFTER[tok])]
            i += 1
            continue
        words.append((kind, tok))
        i += 1
    return words


def _expression(tokens: list[tuple[str, str]]) -> tuple[str, dict[str, tuple[str, str]]]:
    """The tokens as Python arithmetic over placeholder names, juxtaposition as ``*``.

    Numbers and unit names become placeholders (``_0``, ``_1``) so that the
    parser never sees a literal or a name it would read differently from pint.
    """
    parts: list[str] = []
    slots: dict[str, tuple[str, str]] = {}
    prev_operand = False
    for kind, tok in tokens:
        operand_start = kind in ("number", "name") or tok == "("
        if prev_operand and operand_start:
            parts.append("*")
        if kind in ("number", "name"):
            slot = f"_{len(slots)}"
            slots[slot] = (kind, tok)
            parts.append(slot)
        else:
            parts.append(tok)
        prev_operand = kind in ("number", "name") or tok == ")"
    return " ".join(parts), slots


def _number(tok: str, fail: Any) -> int | float:
    # integers stay integers, as pint reads them ("2080 lb" has the magnitude 2080)
    value: int | float = int(tok) if tok.isdigit() else float(tok)
    if isinstance(value, float) and value in (float("inf"), float("-inf")):
        raise fail(f"number {shown(tok, 20)} is too large (at most about 1e308)")
    return value


def _unit_names() -> list[str]:
    return list(ureg._units.keys())


def _unit_name(name: str, text: str, fail: Any) -> str:
    """The registry's canonical name for ``name`` (one identifier), or a UnitError."""
    if name.lower() in ("inf", "infinity", "nan"):
        raise fail(f"{name!r} is not a finite number")
    try:
        return str(ureg.get_name(name))
    except pint.errors.UndefinedUnitError:
        close = difflib.get_close_matches(name, _unit_names(), n=3, cutoff=0.7)
        hint = (": did you mean " + " or ".join(repr(c) for c in close) + "?") if close else ""
        raise UnitError(f"unknown unit {shown(name)} in {shown(text)}{hint}") from None
    except pint.errors.OffsetUnitCalculusError:
        raise fail(f"an offset unit such as {shown(name)} takes no prefix") from None


def _failer(text: str, what: str) -> Any:
    def fail(msg: str) -> UnitError:
        return UnitError(f"cannot read {shown(text)} as {what}: {msg}")
    return fail


def _evaluate(text: str, fail: Any, as_unit: bool) -> Any:
    from .expressions import walk

    if len(text) > MAX_TEXT:
        raise fail(f"longer than {MAX_TEXT} characters ({len(text)})")
    tokens = _tokens(text, fail)
    if not tokens:
        return ureg.Unit("") if as_unit else Q_(1)
    expr, slots = _expression(tokens)
    try:
        tree = ast.parse(expr, mode="eval")
    except (SyntaxError, RecursionError, MemoryError, ValueError):
        raise fail("not a number and units such as '64.5 psi' or '30 psi/V'") from None

    def lookup(slot: str) -> Any:
        kind, tok = slots[slot]
        if kind == "number":
            return _number(tok, fail)
        if tok == "dimensionless":
            return ureg.Unit("") if as_unit else Q_(1)
        cname = _unit_name(tok, text, fail)
        container = ureg.UnitsContainer({cname: 1}) if cname else ureg.UnitsContainer()
        return ureg.Unit(container) if as_unit else Q_(1, container)

    try:
        return walk(tree, lookup, fail, constants=False)
    except UnitError:
        raise
    except Exception as exc:  # pint's arithmetic on units: -ft, an offset unit times another
        raise fail(f"not a quantity ({type(exc).__name__})") from None


@lru_cache(maxsize=1024)
def _quantity_cached(text: str) -> Any:
    # bounded: at most 1024 texts of at most MAX_TEXT characters, finite magnitudes
    return _evaluate(text, _failer(text, "a quantity"), as_unit=False)


def parse_quantity(text: str | int | float, *, source: str | None = None,
                   field: str | None = None) -> Any:
    """Read ``"2080 lb"``, ``"30 psi/V"`` or a bare number as a pint Quantity.

    The text is read here, never by pint's parser; a bare number is
    dimensionless.  Anything else is a :class:`UnitError` naming the field.
    """
    if isinstance(text, bool):
        raise UnitError("expected a number or a quantity such as '64.5 psi', got a boolean",
                        source=source, field=field)
    if isinstance(text, int | float):
        return Q_(finite_float(text, error=UnitError, source=source, field=field),
                  ureg.dimensionless)
    if not isinstance(text, str):
        raise UnitError(f"expected a quantity string such as '64.5 psi', got "
                        f"{type(text).__name__}", source=source, field=field)
    stripped = text.strip()
    if len(stripped) > MAX_TEXT:
        raise UnitError(f"quantity text longer than {MAX_TEXT} characters ({len(stripped)})",
                        source=source, field=field)
    try:
        q = _quantity_cached(stripped)
    except UnitError as exc:
        raise UnitError(exc.message, source=source, field=field) from None
    if not isinstance(q, pint.Quantity):
        # a bare number, dimensionless as pint gives it
        q = Q_(q, ureg.dimensionless)
    mag = q.magnitude
    # an int magnitude is bounded by the walker; a float must be finite
    if not isinstance(mag, int) and (not isinstance(mag, float) or mag != mag
                                     or mag in (float("inf"), float("-inf"))):
        raise UnitError(f"value {shown(text)} is not a finite number", source=source,
                        field=field)
    return q


@lru_cache(maxsize=256)
def _unit_cached(text: str) -> Any:
    fail = _failer(text, "a unit")
    u = _evaluate(text, fail, as_unit=True)
    if isinstance(u, pint.Quantity):
        # "1/s" is a unit; "30 psi" is not
        if u.magnitude != 1:
            raise fail("a unit has no number in it (write the number in the value)")
        u = u.units
    elif not isinstance(u, pint.Unit):
        if u != 1:
            raise fail("a unit has no number in it (write the number in the value)")
        u = ureg.Unit("")
    container = u._units
    if len(container) > 1 or any(v != 1 for v in container.values()):
        # as pint reads a unit expression: an offset unit among others is a difference
        fixed = ureg.UnitsContainer()
        for name, power in container.items():
            if power == 0:
                continue
            if not ureg._units[name].is_multiplicative:
                name = "delta_" + name
            fixed = fixed.add(name, power)
        u = ureg.Unit(fixed)
    return u


def parse_unit(text: str, *, source: str | None = None, element: str | None = None,
               field: str | None = None) -> Any:
    """A unit string (``"psi/V"``, ``"ft*lbf"``, ``"1/s"``, ``""``) as a pint Unit.

    Every unit text that can come from a user (a channel's unit, a sweep axis
    unit, the unit a value is converted to) goes through here instead of
    ``ureg.Unit(text)`` or ``q.to(text)``.
    """
    if not isinstance(text, str):
        raise UnitError(f"a unit must be a string, got {type(text).__name__}", source=source,
                        element=element, field=field)
    stripped = text.strip()
    if len(stripped) > MAX_TEXT:
        raise UnitError(f"unit text longer than {MAX_TEXT} characters ({len(stripped)})",
                        source=source, element=element, field=field)
    try:
        return _unit_cached(stripped)
    except UnitError as exc:
        raise UnitError(exc.message, source=source,
                        element=element, field=field) from None


def to_float(q: Any, unit: str | Any, *, source: str | None = None,
             element: str | None = None, field: str | None = None) -> float:
    """Magnitude of ``q`` in ``unit``; a dimension mismatch is a UnitError."""
    target = parse_unit(unit, source=source, element=element, field=field) \
        if isinstance(unit, str) else unit
    try:
        if not isinstance(q, pint.Quantity):
            q = Q_(float(q), ureg.dimensionless)
        value = float(q.to(target).magnitude)
    except pint.errors.DimensionalityError:
        need = (unit if isinstance(unit, str) else f"{unit:~}") or "a dimensionless number"
        raise UnitError(f"has units of {q.units:~} but {need} is needed", source=source,
                        element=element, field=field) from None
    except OverflowError:
        raise UnitError(f"{shown(q.magnitude)} is too large once converted", source=source,
                        element=element, field=field) from None
    if value != value or value in (float("inf"), float("-inf")):
        raise UnitError(f"evaluates to {value}, not a finite number", source=source,
                        element=element, field=field)
    return value
