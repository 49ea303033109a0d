"""Physical quantities <-> volts: evaluating a patch's numbers.

A patch states physical data with units and scale factors as physical units
per volt (Appendix IV: ``alpha_PE = 4320 psfa/volt``).  Pot settings,
initial conditions and limits are expressions of those names, evaluated here
into the plain floats the engine runs on.  ``alpha_t`` is the time scale,
computer seconds per second of the real machine (100 for the Pescara runs).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import pint

from .errors import (
    ExpressionError,
    PatchError,
    SettingError,
    UnitError,
    finite_float,
    listing,
    shown,
)
from .expressions import evaluate, names_in
from .patch import Patch
from .units import Q_, parse_quantity, to_float, ureg

STANDARD_RC = Q_(1.0, "s")
"""The integrators' standard time constant, 1 megohm x 1 microfarad (Appendix IV, III.A).

``V`` (one volt) is a name in expressions too, for settings such as
``x_p/alpha_x/(50*V)``: a pot on the 50 V reference.

Available in expressions as ``RC``: an integrator's pot setting is its gain
``a/(R C)`` times ``RC``, e.g. ``alpha_xd/(alpha_x*alpha_t)*RC`` = 0.480."""


@dataclass
class Namespace:
    """Every named quantity of a patch, evaluated, with settings applied."""

    values: dict[str, Any]
    alpha_t: float
    overridden: set[str] = field(default_factory=set)
    changed: frozenset[str] = field(default_factory=frozenset, repr=False, compare=False)
    """The names whose values the settings change: ``overridden`` and the derived
    quantities that read them (directly or through one another)."""
    roots: dict[str, float] | None = field(default=None, repr=False, compare=False)
    """Magnitudes in SI root units, when every unit is multiplicative (the fast path)."""
    stated: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)
    """The patch's parameters and scale factors as its text states them (shared by every
    namespace of the patch: a value not overridden is the very object)."""
    stated_roots: dict[str, float] = field(default_factory=dict, repr=False, compare=False)
    """Their magnitudes in SI root units, once worked out (shared, like ``stated``)."""
    memo: dict[Any, Any] = field(default_factory=dict, repr=False, compare=False)
    """What is worked out from this namespace alone and asked for again, by key (a
    network keeps its namespaces by settings: ``Network.namespace``)."""

    def __getitem__(self, key: str) -> Any:
        return self.values[key]


def _coerce_setting(name: str, value: Any, like: Any) -> Any:
    """A user's value for parameter ``name``, in units compatible with ``like``."""
    if isinstance(value, pint.Quantity):
        q = value
    elif isinstance(value, int | float) and not isinstance(value, bool) and like.dimensionality:
        # a bare number is taken in the unit the patch states the parameter in (as below,
        # without first making it a dimensionless quantity: a sweep sets thousands)
        return Q_(finite_float(value, error=SettingError, field=name), like._units)
    else:
        try:
            q = parse_quantity(value, field=name)
        except UnitError as exc:
            raise SettingError(exc.message, field=name) from None
    # (an empty dimensionality is what pint's ``dimensionless`` tests, which converts to
    # root units first; the dimensionality is cached)
    if not q.dimensionality and like.dimensionality:
        # a bare number is taken in the unit the patch states the parameter in
        q = Q_(float(q.magnitude), like.units)
    if q.dimensionality != like.dimensionality:
        raise SettingError(f"needs units of {like.units:~} (e.g. '{like:~g}'), got {q.units:~}",
                           field=name)
    mag = float(q.magnitude)
    if not math.isfinite(mag):
        raise SettingError("must be a finite number", field=name)
    return q


@dataclass
class _Stated:
    """What a patch's text fixes, worked out once per text (see :func:`_stated`)."""

    values: dict[str, Any]
    """The parameters and scale factors as quantities (shared, never changed in place)."""
    roots: dict[str, float] = field(default_factory=dict)
    """Their magnitudes in SI root units, filled when first needed
    (:func:`beac.engine.compile._roots`)."""
    reads: dict[str, frozenset[str]] = field(default_factory=dict)
    """Derived expression text -> the names it reads."""
    derived: dict[str, tuple[str, Any]] = field(default_factory=dict)
    """Derived name -> (its text, its value) where it reads no setting, only the text's
    own values."""
    alpha_t: float | None = None
    """The stated time scale as a float (None until read)."""


def _stated(patch: Patch) -> _Stated:
    """The patch's parameters and scale factors as quantities, as its text states them,
    with room for what follows from them alone.

    Read once per patch text and kept on the patch (a sweep builds a namespace per point,
    and reading the forty quantities of the Pescara patch was a tenth of a point's time);
    the quantities are shared, never changed in place."""
    sections = (patch.parameters, patch.scale)
    key = tuple((name, spec.value) for section in sections for name, spec in section.items())
    kept = patch.__dict__.get("_stated")
    if kept is not None and kept[0] == key:
        return kept[1]
    # parameters and scale factors are quantities; expressions go to [derived]
    out = _Stated({name: parse_quantity(spec.value, source=patch.source, field=name)
                   for section in sections for name, spec in section.items()})
    patch.__dict__["_stated"] = (key, out)
    return out


ONE_VOLT = Q_(1.0, "V")


def namespace(patch: Patch, params: Mapping[str, Any] | None = None) -> Namespace:
    """Evaluate parameters, scale factors and derived quantities of ``patch``.

    A derived quantity that reads no setting (directly or through another derived one)
    is the patch's own: it is evaluated once per patch text and shared."""
    src = patch.source
    params = dict(params or {})
    rec = _stated(patch)
    stated = rec.values
    values: dict[str, Any] = {"RC": STANDARD_RC, "V": ONE_VOLT, **stated}
    pending = {name: str(spec.value) for name, spec in patch.derived.items()}
    unknown = [k for k in params if k not in values and k not in pending]
    if unknown:
        known = listing(sorted(patch.parameters))
        raise SettingError(f"patch '{patch.id}' has no parameter {shown(unknown[0])} (its "
                           f"parameters: {known})", field=unknown[0])
    overridden = set()
    for name, val in params.items():
        if name in patch.derived:
            raise SettingError(f"{shown(name)} is derived from other parameters and cannot be set",
                               field=name)
        if name in values:
            values[name] = _coerce_setting(name, val, values[name])
        else:
            values[name] = _coerce_setting(name, val, Q_(1.0, ureg.dimensionless))
            pending.pop(name, None)
        overridden.add(name)
    # derived quantities in dependency order
    deps = {}
    for name, text in pending.items():
        reads = rec.reads.get(text)
        if reads is None:
            try:
                reads = frozenset(names_in(text))
            except ExpressionError as exc:
                raise ExpressionError(exc.message, source=src, field=name) from None
            rec.reads[text] = reads
        deps[name] = reads & set(pending)
    changed = set(overridden)       # the names whose values these settings change
    done: set[str] = set()
    while pending:
        ready = [n for n in pending if deps[n] <= done]
        if not ready:
            raise PatchError(f"derived quantities depend on each other in a loop: "
                             f"{', '.join(sorted(pending))}", source=src, field="derived")
        for n in sorted(ready):
            text = pending.pop(n)
            if rec.reads[text] & changed:
                values[n] = evaluate(text, values, source=src, field=n)
                changed.add(n)
            else:
                own = rec.derived.get(n)
                if own is None or own[0] != text:
                    own = (text, evaluate(text, values, source=src, field=n))
                    rec.derived[n] = own
                values[n] = own[1]
            done.add(n)
    alpha_t = 1.0
    if "alpha_t" in values:
        if "alpha_t" not in changed and rec.alpha_t is not None:
            alpha_t = rec.alpha_t
        else:
            alpha_t = to_float(values["alpha_t"], "", source=src, field="scale.alpha_t")
            if alpha_t <= 0:
                raise PatchError("alpha_t must be positive", source=src, field="scale.alpha_t")
            if "alpha_t" not in changed:
                rec.alpha_t = alpha_t
    return Namespace(values, alpha_t, overridden, frozenset(changed), stated=stated,
                     stated_roots=rec.roots)


def number(expr: Any, ns: Namespace, unit: str, *, source: str, element: str | None,
           field: str, dimensionless_as: str | None = None) -> float:
    """Evaluate ``expr`` to a float in ``unit``.

    With ``dimensionless_as`` a bare number is read in that unit (volts for an
    IC written as ``-2.15``).
    """
    q = evaluate(expr, ns.values, source=source, element=element, field=field)
    if dimensionless_as is not None and q.dimensionless:
        return to_float(q, "", source=source, element=element, field=field)
    return to_float(q, unit, source=source, element=element, field=field)


def channel_factor(scale: Any, unit: str, ns: Namespace, source: str, name: str) -> float:
    """Physical units (``unit``) per volt of a channel."""
    q = evaluate(scale, ns.values, source=source, field=f"channels.{name}.scale")
    # volts per volt, or a dimensionless scale read in its own units ("50 percent": 0.5)
    target = "" if unit == "V" or q.dimensionless else f"{unit}/V"
    return to_float(q, target, source=source, field=f"channels.{name}.scale")
