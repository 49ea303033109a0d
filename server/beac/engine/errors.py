"""Typed errors of the simulated BEAC.

Every error says *where* (file, element, field) and *what to fix*, so that
a user who mistyped a patch, a ``--set`` or a websocket message can act on
the message alone.
"""

from __future__ import annotations

from collections.abc import Iterable


class BeacError(Exception):
    """Base class of every error the engine raises on purpose."""

    def __init__(
        self,
        message: str,
        *,
        source: str | None = None,
        element: str | None = None,
        field: str | None = None,
    ) -> None:
        self.message = message
        self.source = source
        self.element = element
        self.field = field
        super().__init__(self.__str__())

    def location(self) -> str:
        parts = []
        if self.source:
            parts.append(self.source)
        if self.element:
            parts.append(f"element {self.element}")
        if self.field:
            parts.append(f"field '{self.field}'")
        return ", ".join(parts)

    def __str__(self) -> str:
        where = self.location()
        return f"{where}: {self.message}" if where else self.message

    def to_dict(self) -> dict[str, str | None]:
        return {
            "type": type(self).__name__,
            "message": self.message,
            "source": self.source,
            "element": self.element,
            "field": self.field,
        }


class PatchError(BeacError):
    """A patch file is malformed or inconsistent (found while loading)."""


class ExpressionError(PatchError):
    """An expression (pot setting, initial condition, …) cannot be evaluated."""

    unknown: str | None = None
    """The name it does not know, when that is what failed."""


class UnitError(PatchError):
    """A quantity has an unknown unit or the wrong dimension."""


class CompileError(BeacError):
    """The wiring cannot be turned into a network (unconnected input, loop, …)."""


class SettingError(BeacError):
    """A run-time setting (pot, parameter, hardware error, mode) is invalid."""


class IntegrationError(BeacError):
    """The integration cannot go on (step size underflow, non-finite state, …)."""


MAX_SHOWN_TEXT = 60
"""User text echoed in a message is cut to this many characters."""
MAX_SHOWN_DIGITS = 12
"""A longer integer is shown as its first digits and its length."""


def shown(value: object, limit: int = MAX_SHOWN_TEXT) -> str:
    """A user's value as a message shows it: short, printable, never a 300-digit number.

    Every message that echoes what a user typed goes through here, so a huge
    integer, a megabyte of text or a lone surrogate cannot make the message
    itself the problem (too long to read, or unencodable as UTF-8).
    """
    if isinstance(value, bool):
        return repr(value)
    if isinstance(value, int):
        digits = str(abs(value)) if value.bit_length() < 4000 else None
        if digits is None:
            return f"an integer of about {int(value.bit_length() * 0.30103) + 1} digits"
        if len(digits) <= MAX_SHOWN_DIGITS:
            return str(value)
        sign = "-" if value < 0 else ""
        return f"{sign}{digits[:6]}... ({len(digits)} digits)"
    if isinstance(value, float | complex):
        return repr(value)
    text = value if isinstance(value, str) else type(value).__name__
    # repr escapes what cannot be printed or encoded (a lone surrogate from JSON "\ud800")
    body = repr(text[:limit])
    if len(text) > limit:
        return f"{body[:-1]}...{body[-1]} ({len(text)} characters)"
    return body


def finite_float(value: object, *, error: type[BeacError], what: str = "a number",
                 source: str | None = None, element: str | None = None,
                 field: str | None = None) -> float:
    """``value`` (an int or a float from TOML or JSON) as a finite float, or ``error``.

    ``float(10**400)`` raises OverflowError and ``math.isfinite`` of a huge int
    does too; a user's number must be refused with the field named instead.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise error(f"expected {what}, got {shown(value)}", source=source, element=element,
                    field=field)
    try:
        out = float(value)
    except OverflowError:
        raise error(f"{shown(value)} is too large (at most about 1e308)", source=source,
                    element=element, field=field) from None
    if out != out or out in (float("inf"), float("-inf")):
        raise error(f"value {shown(value)} is not finite", source=source,
                    element=element, field=field)
    return out


MAX_LISTED = 12
"""A list of valid names in a message shows this many, then says how many more."""


def a_type(name: str) -> str:
    """``a summer``, ``an integrator``: an element type's name with its article (type names
    are lower case, from their first letter)."""
    return f"{'an' if name[:1] in 'aeiou' else 'a'} {name}"


def listing(names: Iterable[str], limit: int = MAX_LISTED) -> str:
    """``a, b, c`` or ``a, b, ... and 40 more``: the valid names a message offers."""
    items = list(names)
    if not items:
        return "none"
    head = ", ".join(items[:limit])
    return head if len(items) <= limit else f"{head}, ... and {len(items) - limit} more"
