"""Physical quantities at the edges of the engine (pint).

Inside the engine everything is volts and computer seconds; patches state
physical data with units ("2080 lb", "64.5 psi") and scale factors as
physical units per volt ("30 psi/V").  One shared registry is used so that
quantities from different patches combine.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import pint

from .errors import UnitError

ureg = pint.UnitRegistry(autoconvert_offset_to_baseunit=True)
ureg.define("psia = psi")
ureg.define("psfa = lbf / foot ** 2")
ureg.define("psf = lbf / foot ** 2")
Q_ = ureg.Quantity

_MAX_TEXT = 200


@lru_cache(maxsize=4096)
def _parse_cached(text: str) -> Any:
    return Q_(text)


def parse_quantity(text: str | int | float, *, source: str | None = None,
                   field: str | None = None) -> Any:
    """Parse ``"2080 lb"`` or a bare number into a pint Quantity.

    pint's own parser is used (it tokenises and never calls ``eval``).
    A bare number is dimensionless.
    """
    if isinstance(text, bool):
        raise UnitError("expected a number or a quantity such as '64.5 psi', got a boolean",
                        source=source, field=field)
    if isinstance(text, int | float):
        if not math.isfinite(float(text)):
            raise UnitError(f"value {text!r} is not finite", source=source, field=field)
        return Q_(float(text), ureg.dimensionless)
    if not isinstance(text, str):
        raise UnitError(f"expected a quantity string such as '64.5 psi', got {type(text).__name__}",
                        source=source, field=field)
    if len(text) > _MAX_TEXT:
        raise UnitError(f"quantity text longer than {_MAX_TEXT} characters",
                        source=source, field=field)
    try:
        q = _parse_cached(text.strip())
    except pint.errors.UndefinedUnitError as exc:
        raise UnitError(f"unknown unit in {text!r}: {exc}", source=source, field=field) from None
    except Exception as exc:  # pint raises several parse error types
        raise UnitError(f"cannot read {text!r} as a quantity ({type(exc).__name__})",
                        source=source, field=field) from None
    if not isinstance(q, pint.Quantity):
        q = Q_(float(q), ureg.dimensionless)
    mag = q.magnitude
    if not isinstance(mag, int | float) or not math.isfinite(float(mag)):
        raise UnitError(f"value {text!r} is not a finite number", source=source, field=field)
    return q


def to_float(q: Any, unit: str, *, source: str | None = None, element: str | None = None,
             field: str | None = None) -> float:
    """Magnitude of ``q`` in ``unit``; a dimension mismatch is a UnitError."""
    try:
        if not isinstance(q, pint.Quantity):
            q = Q_(float(q), ureg.dimensionless)
        value = float(q.to(unit).magnitude)
    except pint.errors.DimensionalityError:
        need = unit or "a dimensionless number"
        raise UnitError(f"has units of {q.units:~} but {need} is needed", source=source,
                        element=element, field=field) from None
    if not math.isfinite(value):
        raise UnitError(f"evaluates to {value}, not a finite number", source=source,
                        element=element, field=field)
    return value
