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
from collections.abc import Callable, Mapping
from functools import lru_cache
from typing import Any

from .errors import ExpressionError
from .units import Q_, ureg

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


def _parse(text: str, source: str | None, element: str | None, field: str | None) -> ast.AST:
    if len(text) > _MAX_LEN:
        raise ExpressionError(f"expression longer than {_MAX_LEN} characters",
                              source=source, element=element, field=field)
    try:
        return ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"cannot parse expression {text!r}: {exc.msg}",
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
        value = float(text)
        if not math.isfinite(value):
            raise ExpressionError(f"value {text!r} is not finite", source=source,
                                  element=element, field=field)
        return Q_(value, ureg.dimensionless)
    if not isinstance(text, str):
        raise ExpressionError(f"expected a number or an expression string, got "
                              f"{type(text).__name__}", source=source, element=element,
                              field=field)
    tree = _parse(text, source, element, field)

    def fail(msg: str) -> ExpressionError:
        return ExpressionError(f"{msg} in {text!r}", source=source, element=element, field=field)

    def walk(node: ast.AST, depth: int) -> Any:
        if depth > _MAX_DEPTH:
            raise fail("expression nested too deeply")
        if isinstance(node, ast.Expression):
            return walk(node.body, depth + 1)
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, int | float):
                raise fail(f"constant {node.value!r} is not a number")
            return Q_(float(node.value), ureg.dimensionless)
        if isinstance(node, ast.Name):
            if node.id in names:
                v = names[node.id]
                return v if hasattr(v, "units") else Q_(float(v), ureg.dimensionless)
            if node.id in _CONSTS:
                return Q_(_CONSTS[node.id], ureg.dimensionless)
            known = ", ".join(sorted(names)) or "none"
            raise fail(f"unknown name '{node.id}' (known names: {known})")
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
            v = walk(node.operand, depth + 1)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            a = walk(node.left, depth + 1)
            b = walk(node.right, depth + 1)
            if isinstance(node.op, ast.Pow):
                if not b.dimensionless:
                    raise fail("an exponent must be dimensionless")
                b = float(b.to("").magnitude)
                if abs(b) > 64:
                    raise fail("exponent larger than 64")
            try:
                return _BINOPS[type(node.op)](a, b)
            except ZeroDivisionError:
                raise fail("division by zero") from None
            except Exception as exc:
                raise fail(f"cannot combine quantities ({exc})") from None
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            fname = node.func.id
            args = [walk(a, depth + 1) for a in node.args]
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
            raise fail(f"function '{fname}' is not allowed")
        raise fail(f"'{type(node).__name__}' is not allowed (only numbers, names, + - * / ** "
                   "and sqrt, abs, min, max, exp, log, sin, cos, tan)")

    result = walk(tree, 0)
    mag = result.magnitude
    if not isinstance(mag, int | float) or not math.isfinite(float(mag)):
        raise ExpressionError(f"{text!r} evaluates to {mag}, not a finite number",
                              source=source, element=element, field=field)
    return result


FloatFn = Callable[[Mapping[str, float]], float]


@lru_cache(maxsize=4096)
def float_function(text: str) -> FloatFn:
    """``text`` compiled to a function of plain floats (magnitudes in SI root units).

    For the fast path of a sweep: the expression has already been evaluated
    once with pint (:func:`evaluate`), which checked every name, dimension and
    function, so here only the arithmetic is left.  In coherent SI units a
    dimensionless result has the same magnitude as the quantity itself.
    """
    tree = _parse(text, None, None, None)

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
            return lambda ns: op(a(ns), b(ns))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            fn = _FUNCS.get(node.func.id) or _DIMLESS_FUNCS[node.func.id]
            args = [build(x) for x in node.args]
            return lambda ns: fn(*(g(ns) for g in args))
        raise ExpressionError(f"cannot compile {text!r}")  # pragma: no cover - validated

    return build(tree)
