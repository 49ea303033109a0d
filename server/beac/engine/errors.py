"""Typed errors of the simulated BEAC.

Every error says *where* (file, element, field) and *what to fix*, so that
a user who mistyped a patch, a ``--set`` or a websocket message can act on
the message alone.
"""

from __future__ import annotations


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


class UnitError(PatchError):
    """A quantity has an unknown unit or the wrong dimension."""


class CompileError(BeacError):
    """The wiring cannot be turned into a network (unconnected input, loop, …)."""


class SettingError(BeacError):
    """A run-time setting (pot, parameter, hardware error, mode) is invalid."""


class IntegrationError(BeacError):
    """The integration cannot go on (step size underflow, non-finite state, …)."""
