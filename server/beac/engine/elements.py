"""The BEAC's computing elements: what each type takes and what it computes.

This module is the catalogue: field names, their meaning, their units and the
documented defaults of each element's hardware errors.  The arithmetic itself
lives in :mod:`beac.engine.kernel` (compiled), driven by the arrays that
:mod:`beac.engine.compile` builds from this catalogue.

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

from dataclasses import dataclass, field

LINEAR_RANGE_V = 50.0
"""BEAC amplifiers are linear to 50 V (Appendix VI)."""

GLOW_TUBE_V = 51.0
"""A glow tube shorts an amplifier's output at about 51 V (Appendix VI)."""


@dataclass(frozen=True)
class ErrorField:
    """One hardware error of an element: its meaning, unit and default."""

    name: str
    unit: str
    default: float
    meaning: str


@dataclass(frozen=True)
class ElementType:
    """What a patch may write for one element type."""

    name: str
    required: tuple[str, ...]
    optional: tuple[str, ...]
    amplifier: bool
    description: str
    errors: tuple[ErrorField, ...] = field(default=())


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

TYPES: dict[str, ElementType] = {
    "reference": ElementType(
        "reference", ("volts",), ("meaning",), False,
        "a reference voltage source (the BEAC's +-50 V supplies, or any constant)"),
    "pot": ElementType(
        "pot", ("from", "pot"), ("meaning",), False,
        "a coefficient potentiometer on a signal: output = a * input, 0 <= a <= 1"),
    "summer": ElementType(
        "summer", ("inputs",), ("limit", "meaning"), True,
        "operational amplifier as inverting summer; an optional diode limiter "
        "clamps its output between limit.lo and limit.hi (volts)",
        (_OFFSET,)),
    "integrator": ElementType(
        "integrator", ("inputs",), ("ic", "limit", "reset", "meaning"), True,
        "operational amplifier as summing integrator with initial condition 'ic' "
        "(volts); an optional diode limiter stops the integration at limit.lo or "
        "limit.hi and resumes it the instant the input reverses (Fig. 18); an "
        "optional IC relay ('reset') holds it at its IC while a relay is energized "
        "or released (Fig. 9, section 13)",
        (ErrorField("drift", "V/s", 1e-4,
                    "integrator drift in volts per second of computer time (grid current "
                    "and capacitor leakage, without the automatic balancing)"),)),
    "highgain": ElementType(
        "highgain", ("inputs",), ("a", "b", "linear", "meaning"), True,
        "high-gain amplifier with diode feedback (Appendix II item 4; Figs. 23, 25): "
        "output = -linear*u - a when u > 0 and -linear*u + b when u < 0, where u is "
        "the weighted sum of its inputs; it drives relays and forms Coulomb friction",
        (_OFFSET,)),
    "multiplier": ElementType(
        "multiplier", ("x", "y"), ("kind", "meaning"), True,
        "electronic multiplier: Boeing gives +x*y/50, Donner -x*y/100 (Appendix II "
        "items 5, 6)", MULTIPLIER_ERRORS),
    "divider": ElementType(
        "divider", ("inputs", "divisor"), ("kind", "scale", "meaning"), True,
        "an amplifier with a multiplier in its feedback divides its input sum by the "
        "divisor (Appendix II item 8): output = -scale*u/divisor (Donner: scale=100); "
        "the divisor must stay negative or the loop turns unstable (Fig. 9 note 4)",
        (_OFFSET,)),
    "switch": ElementType(
        "switch", ("relay", "energized", "released"), ("meaning",), False,
        "a relay contact: passes 'energized' while the relay is energized and "
        "'released' otherwise (use \"0\" for an open contact)"),
    "relay": ElementType(
        "relay", ("driver",), ("when", "meaning"), False,
        "a relay driven by a high-gain amplifier (Fig. 25): energized while the "
        "driver's input sum is positive (when='positive') or negative",
        (ErrorField("delay", "s", 0.005,
                    "pull-in and drop-out delay of the relay, seconds of computer time"),)),
    "funcgen": ElementType(
        "funcgen", ("from", "points"), ("meaning",), True,
        "diode function generator: a piecewise-linear function of its input with "
        "breakpoints in volts (points = [[x, y], ...]); extended linearly past the "
        "end points"),
}


def error_fields(type_name: str) -> dict[str, ErrorField]:
    return {e.name: e for e in TYPES[type_name].errors}
