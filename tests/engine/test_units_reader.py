"""The project's quantity reader means exactly what pint's parser meant.

Every quantity and unit string of the patch library (and the unit strings
the engine converts to) is read both ways, by pint's own parser and by
``units.parse_quantity`` / ``units.parse_unit``, and the results must be the
same quantity: same units, same magnitude, same number type.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import pytest

from beac.engine.patch import PATCH_DIR
from beac.engine.units import Q_, parse_quantity, parse_unit, ureg


def _library() -> tuple[list[str], list[str]]:
    quantities: set[str] = set()
    units: set[str] = {"", "V", "1/s"}
    for path in sorted(Path(PATCH_DIR).rglob("*.toml")):
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
        for section in ("parameters", "scale"):
            for val in doc.get(section, {}).values():
                v = val["value"] if isinstance(val, dict) else val
                if isinstance(v, str):
                    quantities.add(v)
        for ch in doc.get("channels", {}).values():
            if isinstance(ch, dict) and "unit" in ch:
                units.add(ch["unit"])
                units.add(f"{ch['unit']}/V")
    return sorted(quantities), sorted(units)


QUANTITIES, UNITS = _library()
# the spellings the issue names, and pint's implicit multiplication and word forms
MORE_QUANTITIES = ["2080 lb", "30 psi/V", "ft lbf", "2 s ft", "1/24 ft/V", "3 1/s", "-2**2",
                   "3 ft**2**2", "ft**-2 s", "2^3 ft", "(3 ft)**2", "70 degF", "5 ft²",
                   "3 square feet", "2 m/s per V", "1,000 ft", "1 ft + 6 in", "2 kft",
                   "530 degR", "18200.0 BTU/lb", "0.4 lbf*s/ft", "64.5 psia", "4320 psfa/V",
                   "0", "1.30", "1e-3 in", ".5 slug"]
MORE_UNITS = ["ft*lbf", "psi/V", "lb/in**2", "in", "slug", "BTU/lb", "degR", "1/s", "lbf*s/ft",
              "degF", "degF/s", "ft/s**2", "ft**2", "hp", "lb/hr", "1/min", "percent"]


def test_the_library_has_quantities_and_units_to_compare() -> None:
    # a broken collection must not make the comparisons below vacuous
    assert len(QUANTITIES) > 40 and "2080 lb" in QUANTITIES
    assert {"ft*lbf", "psi", "in"} <= set(UNITS)


def _same(a: Any, b: Any) -> None:
    assert a.units == b.units and str(a.units) == str(b.units)
    assert a.magnitude == b.magnitude
    assert type(a.magnitude) is type(b.magnitude)


@pytest.mark.parametrize("text", QUANTITIES + MORE_QUANTITIES)
def test_a_quantity_reads_as_pint_reads_it(text: str) -> None:
    _same(parse_quantity(text), Q_(text))


@pytest.mark.parametrize("text", UNITS + MORE_UNITS)
def test_a_unit_reads_as_pint_reads_it(text: str) -> None:
    mine, theirs = parse_unit(text), ureg.parse_units(text)
    assert mine == theirs and str(mine) == str(theirs)
    # the same conversion factor, so a channel's volts scale as before
    assert Q_(1.0, mine).to_root_units().magnitude == Q_(1.0, theirs).to_root_units().magnitude
