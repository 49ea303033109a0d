"""A small, safe evaluator for the expressions of a patch.

Pot settings, initial conditions and limits may be written as expressions of
physical parameters and scale factors, as Appendix IV of the thesis derives
them (``A_E*alpha_PE/(M*alpha_xdd)``).  Expressions are parsed with
:mod:`ast` and walked node by node: only numbers, names from the patch,
arithmetic and a handful of math functions are allowed.  Nothing is ever
passed to ``eval``.
"""

from __future__ import annotations

import ast
import math
import re
from collections.abc import Callable, Mapping
from functools import lru_cache
from typing import Any

import pint

from .errors import ExpressionError, finite_float, listing, shown
from .units import NUMBER, Q_, ureg

_MAX_LEN = 500
_MAX_DEPTH = 40

_FUNCS: dict[str, Callable[..., Any]] = {
    "sqrt": lambda x: x ** 0.5,
    "abs": abs,
    "min": min,
    "max": max,
}
_DIMLESS_FUNCS: dict[str, Callable[[float], float]] = {
    "exp": math.exp,
    "log": math.log,
    "sin": math.sin,
    "cos": math.cos,
    "tan": math.tan,
}
_CONSTS: dict[str, float] = {"pi": math.pi, "e": math.e}
RESERVED = frozenset(_FUNCS) | frozenset(_DIMLESS_FUNCS) | frozenset(_CONSTS)
"""The names an expression gives a meaning of its own: a patch cannot name a parameter,
scale factor or derived quantity so (its value would hide the constant in one reading of
an expression and not in another, and a reference to it would not count as one)."""

_BINOPS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a ** b,
}


def names_in(text: str) -> set[str]:
    """The free names an expression refers to (for dependency checks)."""
    tree = _parse(text, None, None, None)
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} - set(_CONSTS) - set(_FUNCS) \
        - set(_DIMLESS_FUNCS)


_QUANTITY = re.compile(rf"(?:^|[^\w.]){NUMBER}\s+(?!(?:if|else|and|or|not|in|is|for)\b)[A-Za-z]")
"""A number followed by a word, anywhere in the text: a quantity written where an
expression goes (alone, or inside the expression a composite element built from it)."""


_CACHED_LEN = 200
"""Expressions up to this length keep their parse (a sweep reads the same few expressions
at every point); a bounded number of them, so a flood of distinct ones costs no memory."""


@lru_cache(maxsize=1024)
def _tree(text: str) -> ast.AST:
    return ast.parse(text, mode="eval")


def _parse(text: str, source: str | None, element: str | None, field: str | None) -> ast.AST:
    if len(text) > _MAX_LEN:
        raise ExpressionError(f"expression longer than {_MAX_LEN} characters ({len(text)})",
                              source=source, element=element, field=field)
    try:
        stripped = text.strip()
        # (the walkers only read a tree, so one parse serves every call)
        return _tree(stripped) if len(stripped) <= _CACHED_LEN else ast.parse(stripped,
                                                                                mode="eval")
    except SyntaxError as exc:
        msg, hint = exc.msg, ""
        if _QUANTITY.search(text):
            # (in place of the parser's own guess, "Perhaps you forgot a comma?")
            msg = msg.split(". Perhaps")[0]
            hint = (" (a number with a unit is a parameter: write it in [parameters], "
                    "e.g. tau = \"0.5 s\", and use its name here)")
        raise ExpressionError(f"cannot parse expression {shown(text)}: {msg}{hint}",
                              source=source, element=element, field=field) from None
    except (SyntaxWarning, ValueError, RecursionError, MemoryError):
        # a lone surrogate cannot be encoded for the parser; warnings may be errors
        raise ExpressionError(f"cannot parse expression {shown(text)}",
                              source=source, element=element, field=field) from None


def evaluate(text: str | int | float, names: Mapping[str, Any], *, source: str | None = None,
             element: str | None = None, field: str | None = None) -> Any:
    """Evaluate ``text`` with ``names`` (pint quantities or floats).

    Returns a pint Quantity.  Raises :class:`ExpressionError` naming the
    field for anything outside the allowed grammar.
    """
    if isinstance(text, bool):
        raise ExpressionError("expected a number or an expression, got a boolean",
                              source=source, element=element, field=field)
    if isinstance(text, int | float):
        value = finite_float(text, error=ExpressionError, source=source, element=element,
                             field=field)
        return Q_(value, ureg.dimensionless)
    if not isinstance(text, str):
        raise ExpressionError(f"expected a number or an expression string, got "
                              f"{type(text).__name__}", source=source, element=element,
                              field=field)
    tree = _parse(text, source, element, field)

    def fail(msg: str) -> ExpressionError:
        return ExpressionError(f"{msg} in {shown(text)}", source=source, element=element,
                               field=field)

    def lookup(name: str) -> Any:
        if name in names:
            v = names[name]
            return v if hasattr(v, "units") else Q_(float(v), ureg.dimensionless)
        if name in _CONSTS:
            return Q_(_CONSTS[name], ureg.dimensionless)
        known = sorted(names)
        err = fail(f"unknown name {shown(name)} (known names: {listing(known)})")
        err.unknown = name
        raise err

    result = walk(tree, lookup, fail, constants=True)
    if not hasattr(result, "units"):
        result = Q_(result, ureg.dimensionless)
    mag = result.magnitude
    if not isinstance(mag, int | float) or not _finite(mag):
        raise ExpressionError(f"{shown(text)} evaluates to {shown(mag)}, not a finite number",
                              source=source, element=element, field=field)
    return result


MAX_EXPONENT = 64
"""The largest exponent ``**`` takes (``9**9**9`` would hold the process for minutes)."""
MAX_INT_BITS = 1023
"""An integer magnitude longer than this is no float any more (``float(2**1024)`` overflows)."""


def _finite(mag: Any) -> bool:
    if isinstance(mag, int):
        return mag.bit_length() <= MAX_INT_BITS
    try:
        return math.isfinite(float(mag))
    except (TypeError, ValueError, OverflowError):
        return False


def _magnitude(v: Any) -> Any:
    return v.magnitude if hasattr(v, "magnitude") else v


def walk(tree: ast.AST, lookup: Callable[[str], Any], fail: Callable[[str], Exception], *,
         constants: bool) -> Any:
    """Evaluate a parsed expression node by node: the one walker of user arithmetic.

    ``lookup`` gives the value of a name (a quantity, a unit or a plain number);
    ``constants`` allows number literals in the tree (the quantity reader passes
    numbers as names instead).  Every intermediate result must stay a finite
    number and every exponent at most :data:`MAX_EXPONENT`, so no input can
    make the walk slow or its numbers huge.
    """

    def step(node: ast.AST, depth: int) -> Any:
        if depth > _MAX_DEPTH:
            raise fail("expression nested too deeply")
        if isinstance(node, ast.Expression):
            return step(node.body, depth + 1)
        if isinstance(node, ast.Constant) and constants:
            if isinstance(node.value, bool) or not isinstance(node.value, int | float):
                raise fail(f"constant {shown(node.value)} is not a number")
            if not _finite(node.value):
                raise fail(f"number {shown(node.value)} is too large")
            return Q_(float(node.value), ureg.dimensionless)
        if isinstance(node, ast.Name):
            return lookup(node.id)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
            v = step(node.operand, depth + 1)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            a = step(node.left, depth + 1)
            b = step(node.right, depth + 1)
            if isinstance(node.op, ast.Pow):
                b = _exponent(b, fail)
                if _has_units(a):
                    b = _unit_power(b, fail)
            try:
                out = _BINOPS[type(node.op)](a, b)
            except ZeroDivisionError:
                raise fail("division by zero") from None
            except OverflowError:
                raise fail("a result too large for a number") from None
            except Exception as exc:
                raise fail(f"cannot combine quantities ({exc})") from None
            mag = _magnitude(out)
            if isinstance(mag, int | float) and not _finite(mag):
                raise fail("a result too large for a number")
            return out
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords \
                and constants:
            fname = node.func.id
            args = [step(a, depth + 1) for a in node.args]
            if fname in _FUNCS:
                try:
                    return _FUNCS[fname](*args)
                except Exception as exc:
                    raise fail(f"{fname}() failed ({exc})") from None
            if fname in _DIMLESS_FUNCS:
                if len(args) != 1 or not args[0].dimensionless:
                    raise fail(f"{fname}() takes one dimensionless argument")
                try:
                    return Q_(_DIMLESS_FUNCS[fname](float(args[0].to("").magnitude)),
                              ureg.dimensionless)
                except (ValueError, OverflowError) as exc:
                    raise fail(f"{fname}() failed ({exc})") from None
            raise fail(f"function {shown(fname)} is not allowed")
        if not constants:
            raise fail("only numbers, unit names, * / ** ^ + - and parentheses are allowed")
        raise fail(f"'{type(node).__name__}' is not allowed (only numbers, names, + - * / ** "
                   "and sqrt, abs, min, max, exp, log, sin, cos, tan)")

    return step(tree, 0)


MAX_POWER_DENOMINATOR = 12
"""A power of a quantity with units is a whole number or a fraction k/12 (ft**0.5, ft**(1/3))."""


def _has_units(v: Any) -> bool:
    if isinstance(v, pint.Unit):
        return not v.dimensionless
    return hasattr(v, "units") and not v.dimensionless


def _unit_power(b: Any, fail: Callable[[str], Exception]) -> Any:
    """The exponent of a quantity with units, snapped to a fraction k/12.

    pint keeps a cache entry for every distinct combination of units and
    powers; powers like 1.0000001, 1.0000002, ... would each add one, so a
    unit's power is a whole number or a twelfth of one.
    """
    if isinstance(b, int) or float(b).is_integer():
        return b
    k = round(b * MAX_POWER_DENOMINATOR)
    if abs(b * MAX_POWER_DENOMINATOR - k) > 1e-6:
        raise fail("a power of a quantity with units must be a whole number or a simple "
                   "fraction (ft**0.5, ft**(1/3))")
    return k / MAX_POWER_DENOMINATOR


def _exponent(b: Any, fail: Callable[[str], Exception]) -> Any:
    """An exponent as a plain number: dimensionless and at most MAX_EXPONENT."""
    if isinstance(b, pint.Unit):
        raise fail("an exponent must be a number, not a unit")
    if hasattr(b, "units"):
        if not b.dimensionless:
            raise fail("an exponent must be dimensionless")
        b = b.to("").magnitude
    if not isinstance(b, int):
        b = float(b)
    if not _finite(b) or abs(b) > MAX_EXPONENT:
        raise fail(f"exponent larger than {MAX_EXPONENT}")
    return b


FloatFn = Callable[[Mapping[str, float]], float]


@lru_cache(maxsize=4096)
def float_function(text: str) -> FloatFn:
    """``text`` compiled to a function of plain floats (magnitudes in SI root units).

    For the fast path of a sweep: the expression has already been evaluated
    once with pint (:func:`evaluate`), which checked every name, dimension and
    function, so here only the arithmetic is left.  In coherent SI units a
    dimensionless result has the same magnitude as the quantity itself.  What the
    walker refuses in a value it has not seen (an exponent past :data:`MAX_EXPONENT`,
    an intermediate result that is not a finite real number) raises ArithmeticError:
    the caller then evaluates with pint, which names the fault.
    """
    tree = _parse(text, None, None, None)

    def real(v: Any) -> float:
        if isinstance(v, float | int) and not isinstance(v, bool) and math.isfinite(v):
            return v
        raise ArithmeticError(f"{shown(text)} has a result that is not a finite number")

    def build(node: ast.AST) -> FloatFn:
        if isinstance(node, ast.Expression):
            return build(node.body)
        if isinstance(node, ast.Constant):
            c = float(node.value)
            return lambda ns: c
        if isinstance(node, ast.Name):
            name = node.id
            if name in _CONSTS:
                k = _CONSTS[name]
                return lambda ns: k
            return lambda ns: ns[name]
        if isinstance(node, ast.UnaryOp):
            f = build(node.operand)
            return (lambda ns: -f(ns)) if isinstance(node.op, ast.USub) else f
        if isinstance(node, ast.BinOp):
            a, b, op = build(node.left), build(node.right), _BINOPS[type(node.op)]
            if isinstance(node.op, ast.Pow):
                def power(ns: Mapping[str, float]) -> float:
                    x = b(ns)
                    if not abs(x) <= MAX_EXPONENT:
                        raise ArithmeticError(f"exponent larger than {MAX_EXPONENT}")
                    return real(a(ns) ** x)
                return power
            return lambda ns: real(op(a(ns), b(ns)))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            fn = _FUNCS.get(node.func.id) or _DIMLESS_FUNCS[node.func.id]
            args = [build(x) for x in node.args]
            return lambda ns: real(fn(*(g(ns) for g in args)))
        raise ExpressionError(f"cannot compile {text!r}")  # pragma: no cover - validated

    return build(tree)
