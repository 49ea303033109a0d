"""Automatic amplitude scaling: what Appendix IV does by hand.

A 1959 programmer estimated each variable's largest value, chose a scale factor
(physical units per volt) so that it stays inside the amplifiers' ±50 V, and
worked out the pot settings from the scale factors.  Here:

1. **measure**: run the patch with ideal amplifiers (``unclipped``: no glow tube,
   the patch's own diode limiters kept), so every amplifier's peak is what the
   machine needs, not what the clip allowed;
2. **exponents**: find how each amplifier's volts depend on each scale factor by
   moving the factor a quarter and measuring again (a consistently scaled patch gives
   ``V ∝ α^-e`` with whole or half ``e``: A3 = n P̄ ẋ̄/10 falls by half when α_PE
   doubles); elements whose volts follow no scale factor (comparators with diode
   feedback) are left out;
3. **choose**: each scale factor from the 1–2–5 series, in the unit the patch's
   channels read it in (psi/V, in/V, ft/s/V …), the smallest that keeps every
   amplifier under the headroom; where a shared amplifier is over (A3 reads α_PE
   and α_ẋ) the factor fewest amplifiers read is raised;
4. **pots**: the pots are expressions of the scale factors and are evaluated
   again; where one would leave 0..1 and a ``*_gain`` parameter of value 1 or 10
   appears in it (the patch marks that input's resistor ratio as the
   programmer's choice), that input moves to the other standard gain; otherwise
   the factor that pushed it out goes one step back up.

The result is a set of settings (scale factors and gains) any run can load with
``--set``, a worksheet like Appendix IV's, and the patch file rewritten with them.
Rescaling changes volts, never the machine: the physical results of a run that
did not clip are the same to the solver's tolerance.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..engine.compile import Network, _root_factor, _roots, compile_patch, parse_assignments
from ..engine.elements import LINEAR_RANGE_V
from ..engine.errors import BeacError, PatchError, SettingError
from ..engine.expressions import evaluate, float_function
from ..engine.integrate import Chunk
from ..engine.machine import Machine, options_for
from ..engine.patch import Patch, load_patch
from ..engine.units import parse_quantity, parse_unit, to_float

SERIES = (1.0, 2.0, 5.0)
DEFAULT_HEADROOM_V = 40.0
STANDARD_GAINS = (1.0, 10.0)
_GAIN_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*_gain$")


@dataclass
class ScaleRow:
    """One line of the worksheet: a scale factor, old and new."""

    name: str
    unit: str
    old: float
    new: float
    reads: list[str]           # amplifiers whose volts follow it


@dataclass
class Scaling:
    """A chosen scaling of a patch at one set of settings."""

    patch: str
    headroom_v: float
    settings: dict[str, str]                       # what a run loads: NAME -> value
    rows: list[ScaleRow]
    peaks_v: dict[str, float]                      # amplifier -> peak, original scaling
    new_peaks_v: dict[str, float]                  # amplifier -> peak, new scaling
    exponents: dict[str, dict[str, float]]
    pots_old: dict[str, float]
    pots_new: dict[str, float]
    gains: dict[str, tuple[float, float]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    point: dict[str, str] = field(default_factory=dict)
    """The parameters it was scaled for (``--set``): the rewritten patch keeps them."""

    @property
    def changed(self) -> bool:
        return any(r.old != r.new for r in self.rows) or bool(self.gains)

    def label(self) -> str:
        """A short description for a sweep table: the factors that changed."""
        parts = [f"{r.name}={_fmt(r.new)} {r.unit}" for r in self.rows if r.old != r.new]
        parts += [f"{k}={_fmt(v[1])}" for k, v in self.gains.items()]
        return "; ".join(parts) or "as patched"

    def to_json(self) -> dict[str, Any]:
        return {"patch": self.patch, "headroom_v": self.headroom_v, "settings": self.settings,
                "scale": [r.__dict__ for r in self.rows], "peaks_v": self.peaks_v,
                "new_peaks_v": self.new_peaks_v, "pots_old": self.pots_old,
                "pots_new": self.pots_new,
                "gains": {k: list(v) for k, v in self.gains.items()}, "notes": self.notes,
                "label": self.label()}


def _fmt(v: float) -> str:
    return f"{v:.6g}"


# --- the series ------------------------------------------------------------------------

def series_at_least(x: float) -> float:
    """The smallest value of the 1–2–5 series that is at least ``x`` (within 1e-9)."""
    if not (x > 0 and math.isfinite(x)):
        raise ValueError(f"a scale factor must be positive, got {x!r}")
    k = math.floor(math.log10(x))
    for dec in (k - 1, k, k + 1):
        for m in SERIES:
            v = m * 10.0 ** dec
            if v >= x * (1 - 1e-9):
                return float(f"{v:.12g}")
    return float(f"{10.0 ** (k + 1):.12g}")  # pragma: no cover


def series_next(x: float) -> float:
    """The value of the 1–2–5 series after ``x``."""
    return series_at_least(x * 1.0001)


# --- measuring ---------------------------------------------------------------------------

def _load(patch: Patch | str) -> Patch:
    return patch if isinstance(patch, Patch) else load_patch(patch)


@lru_cache(maxsize=16)
def _network(patch_id: str, source: str) -> Network:
    del source
    return compile_patch(load_patch(patch_id))


class NoScaling(BeacError):
    """No scaling can keep the machine in range: the ideal machine itself halts, or a pot
    would leave 0..1 whatever the factors."""


Advance = Callable[[Machine, float], tuple[Machine, Chunk]]
"""How a measuring run is taken to its end: ``(machine, until) -> (machine, chunk)``.
By default in one ``run_until``; a sweep passes one that keeps to the point's wall-clock
limit and stops on cancel (``beac.jobs.points.advance_bounded``)."""


def _in_one_call(m: Machine, until: float) -> tuple[Machine, Chunk]:
    return m, m.run_until(until)


def peaks(patch: Patch, net: Network, assignments: dict[str, Any], until: float, *,
          rtol: float | None = None, sample_dt: float | None = None,
          advance: Advance = _in_one_call) -> dict[str, float]:
    """Every amplifier's peak |volts| over a run with ideal (unclipped) amplifiers."""
    settings = parse_assignments({**assignments, "unclipped": "on"}, net)
    opts = options_for(patch, rtol=rtol, atol=rtol, sample_dt=sample_dt)
    m = Machine(patch, settings, opts, network=net)
    m, chunk = advance(m, until)
    rows = [chunk.values] + [e.signals[None, :] for e in chunk.events
                             if e.signals is not None]
    allv = np.abs(np.concatenate(rows)) if any(r.size for r in rows) else None
    top = allv.max(axis=0) if allv is not None else np.zeros(net.n_signals)
    out = {amp: float(top[net.signal_index[amp]]) for amp in net.lamp_index}
    if chunk.status != "ok":
        raise NoScaling(f"the unclipped run halted ({chunk.message}): the machine itself "
                        "runs away at these settings, no scaling can help", field="patch")
    return out


def scale_names(patch: Patch) -> list[str]:
    """The amplitude scale factors of a patch (its [scale] table without the time scale)."""
    return [n for n in patch.scale if n != "alpha_t"]


def display_unit(patch: Patch, name: str) -> str:
    """The unit the 1–2–5 series is taken in: that of a channel read with ``name``
    (psi/V for α_PE), else the unit the patch writes it in."""
    for ch in patch.channels.values():
        if str(ch.scale).strip() == name and ch.unit not in ("", "V"):
            return f"{ch.unit}/V"
    q = parse_quantity(patch.scale[name].value, field=name)
    return f"{q.units:~}".replace(" ", "")


def _value(net: Network, assignments: dict[str, Any], name: str, unit: str) -> float:
    ns = net.namespace(parse_assignments(assignments, net))
    return float(ns[name].to(parse_unit(unit)).magnitude)


def exponents(patch: Patch, net: Network, assignments: dict[str, Any], until: float,
              base: dict[str, float] | None = None, *,
              advance: Advance = _in_one_call) -> dict[str, dict[str, float]]:
    """amplifier -> {scale factor: e} with V ∝ α^-e, measured by moving each factor;
    an amplifier whose volts follow no power law is left out."""
    base = base if base is not None else peaks(patch, net, assignments, until,
                                               advance=advance)
    out: dict[str, dict[str, float]] = {a: {} for a, v in base.items() if v > 1e-3}
    for name in scale_names(patch):
        unit = display_unit(patch, name)
        v0 = _value(net, assignments, name, unit)
        # a quarter up (or a fifth down, where that would put a pot past 1): the volts
        # follow exactly in the unclipped machine
        for f in (1.25, 0.8):
            try:
                moved = peaks(patch, net, {**assignments, name: f"{f * v0!r} {unit}"}, until,
                              advance=advance)
                break
            except (NoScaling, SettingError, PatchError):   # halted, or a pot past its end
                continue
        else:
            continue
        for amp in list(out):
            ratio = moved[amp] / base[amp]
            e = -math.log(ratio) / math.log(f) if ratio > 0 else math.inf
            half = round(2 * e) / 2
            if not math.isfinite(e) or abs(e - half) > 0.02:
                out.pop(amp)                  # not a power of this factor: a comparator
            elif half != 0:
                out[amp][name] = half
    return {a: e for a, e in out.items() if e}


# --- choosing ------------------------------------------------------------------------------

def gain_choices(patch: Patch, net: Network, assignments: dict[str, Any]) -> dict[str, float]:
    """The patch's ``*_gain`` parameters at 1 or 10: input gains left to the programmer."""
    ns = net.namespace(parse_assignments(assignments, net))
    out = {}
    for name in patch.parameters:
        if _GAIN_NAME.match(name):
            q = ns[name]
            if getattr(q, "dimensionless", True):
                v = to_float(q, "")
                if v in STANDARD_GAINS:
                    out[name] = v
    return out


def pot_raw(net: Network, assignments: dict[str, Any]) -> dict[str, float]:
    """Every pot's setting as its expression gives it, even outside 0..1."""
    settings = parse_assignments(assignments, net)
    ns = net.namespace(settings)
    out = {}
    for name, pot in net.patch.pots.items():
        if name in settings.pots:
            out[name] = float(settings.pots[name])
        else:
            out[name] = to_float(evaluate(pot.setting, ns.values), "")
    return out


class _Pots:
    """Pot settings for trial scale factors on plain floats (SI root magnitudes), as the
    engine's fast path evaluates them: the choice tries dozens of scalings."""

    def __init__(self, net: Network, assignments: dict[str, Any], units: dict[str, str]
                 ) -> None:
        settings = parse_assignments(assignments, net)
        ns = net.namespace(settings)
        self.roots = _roots(ns)
        self.fixed = {k: float(v) for k, v in settings.pots.items()}
        self.units = {n: _root_factor(u) for n, u in units.items()}
        self.net = net
        self.assignments = assignments
        self.names = units

    def __call__(self, alpha: dict[str, float], gains: dict[str, float]) -> dict[str, float]:
        if self.roots is None:                # offset units somewhere: the slow path
            return pot_raw(self.net, _settings(self.assignments, alpha, self.names, gains))
        r = dict(self.roots)
        for n, v in alpha.items():
            r[n] = v * self.units[n]
        r.update(gains)
        try:
            return {name: self.fixed.get(name, float(float_function(str(pot.setting))(r)))
                    for name, pot in self.net.patch.pots.items()}
        except (ArithmeticError, ValueError):     # pint's path names the fault
            return pot_raw(self.net, _settings(self.assignments, alpha, self.names, gains))


def choose(patch: Patch | str, assignments: dict[str, Any] | None = None, *,
           until: float | None = None, until_real: float | None = None,
           headroom_v: float = DEFAULT_HEADROOM_V,
           exps: dict[str, dict[str, float]] | None = None, net: Network | None = None,
           rtol: float | None = None, advance: Advance = _in_one_call) -> Scaling:
    """Measure a patch at ``assignments`` and choose its scale factors.

    ``exps`` (from an earlier call, :attr:`Scaling.exponents`) saves measuring how the
    volts follow the scale factors again: that depends on the patch, not the point."""
    from .runs import duration_from
    p = _load(patch)
    if not (isinstance(headroom_v, int | float) and 1.0 <= headroom_v <= LINEAR_RANGE_V):
        raise SettingError(f"headroom must be between 1 and {LINEAR_RANGE_V:g} V, got "
                           f"{headroom_v!r}", field="headroom")
    net = net if net is not None else compile_patch(p)
    assignments = dict(assignments or {})
    parse_assignments(assignments, net)             # unknown names: the usual error
    ns0 = net.namespace(parse_assignments(assignments, net))
    t_end = duration_from(p, until, until_real, ns0.alpha_t)
    base = peaks(p, net, assignments, t_end, rtol=rtol, advance=advance)
    if exps is None:
        exps = exponents(p, net, assignments, t_end / 10, None, advance=advance)
    names = scale_names(p)
    units = {n: display_unit(p, n) for n in names}
    old = {n: _value(net, assignments, n, units[n]) for n in names}
    readers = {n: [a for a, e in exps.items() if n in e] for n in names}

    def volts(alpha: dict[str, float]) -> dict[str, float]:
        out = {}
        for a, pk in base.items():
            f = 1.0
            for n, e in exps.get(a, {}).items():
                f *= (old[n] / alpha[n]) ** e
            out[a] = pk * f
        return out

    # start: each factor as small as its own amplifiers allow, from the series
    alpha = {}
    for n in names:
        need = 0.0
        for a in readers[n]:
            e = exps[a]
            if len(e) == 1 and e[n] > 0 and base[a] > 0:
                need = max(need, old[n] * (base[a] / headroom_v) ** (1.0 / e[n]))
        if not readers[n]:
            alpha[n] = old[n]                 # no amplifier follows it: left as it is
        else:
            alpha[n] = series_at_least(need) if need > 0 else series_at_least(old[n])
    notes: list[str] = []
    pot_at = _Pots(net, assignments, units)
    gains0 = gain_choices(p, net, assignments)
    gains = dict(gains0)
    for _ in range(200):
        v = volts(alpha)
        over = [a for a in v if a in exps and v[a] > headroom_v * (1 + 1e-9)]
        if over:
            worst = max(over, key=lambda a: v[a])
            cands = [n for n, e in exps[worst].items() if e > 0]
            n = min(cands, key=lambda n: (len(readers[n]), -exps[worst][n], n))
            alpha[n] = series_next(alpha[n])
            continue
        pots = pot_at(alpha, gains)
        bad = {k: x for k, x in pots.items() if not -1e-9 <= x <= 1 + 1e-9}
        if not bad:
            break
        k, x = next(iter(bad.items()))
        fixed = False
        for g in [g for g in gains if g in _names(patch_pot(p, k))]:
            flip = STANDARD_GAINS[1] if gains[g] == STANDARD_GAINS[0] else STANDARD_GAINS[0]
            again = pot_at(alpha, {**gains, g: flip})
            if -1e-9 <= again[k] <= 1 + 1e-9:
                notes.append(f"pot {k} would be {x:.4g}: its input moves to gain "
                             f"{_fmt(flip)} ({g})")
                gains[g] = flip
                fixed = True
                break
        if fixed:
            continue
        # step back up the factor that lowers this pot toward 0..1
        up = None
        for n in sorted(names, key=lambda n: (len(readers[n]), n)):
            if alpha[n] > old[n] * (1 - 1e-9) and x < 0:
                continue
            test = dict(alpha)
            test[n] = series_next(alpha[n])
            y = pot_at(test, gains)[k]
            if abs(y - min(max(y, 0.0), 1.0)) < abs(x - min(max(x, 0.0), 1.0)):
                up = n
                break
        if up is None:
            raise NoScaling(f"pot {k} would be {x:.4g}, outside 0..1, and no scale factor or "
                            "*_gain parameter brings it back", field=f"pots.{k}")
        notes.append(f"pot {k} would be {x:.4g}: {up} goes one step up instead")
        alpha[up] = series_next(alpha[up])
    else:  # pragma: no cover
        raise NoScaling("no scaling found within 200 steps", field="headroom")
    for n in names:                           # 1440 psf/V is 10 psi/V: not a change
        if math.isclose(alpha[n], old[n], rel_tol=1e-9):
            alpha[n] = old[n]
    settings = _settings({}, {n: a for n, a in alpha.items() if a != old[n]}, units,
                         {g: v for g, v in gains.items() if v != gains0[g]})
    rows = [ScaleRow(n, units[n], old[n], alpha[n], readers[n]) for n in names]
    fixed_params = {k: _text(ns0[k]) for k in assignments if k in p.parameters}
    return Scaling(p.id, float(headroom_v), settings, rows, base, volts(alpha), exps,
                   net.pot_values(parse_assignments(assignments, net)),
                   pot_raw(net, {**assignments, **settings}),
                   {g: (gains0[g], gains[g]) for g in gains if gains[g] != gains0[g]}, notes,
                   fixed_params)


def _text(q: Any) -> str:
    """A quantity as a patch file writes it (``46000 ft*lbf``)."""
    if not hasattr(q, "units"):
        return _fmt(float(q))
    unit = f"{q.units:~}".replace(" ", "")
    return f"{_fmt(float(q.magnitude))} {unit}".strip()


def patch_pot(p: Patch, name: str) -> str:
    return str(p.pots[name].setting)


def _names(expr: str) -> set[str]:
    return set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", expr))


def _settings(assignments: dict[str, Any], alpha: dict[str, float], units: dict[str, str],
              gains: dict[str, float]) -> dict[str, Any]:
    out = dict(assignments)
    for n, v in alpha.items():
        out[n] = f"{_fmt(v)} {units[n]}"
    for g, v in gains.items():
        out[g] = _fmt(v)
    return out


# --- the worksheet and the patch file --------------------------------------------------------

def worksheet(s: Scaling) -> str:
    """Appendix IV's worksheet: each scale factor, the peaks, the pots, old and new."""
    lines = [f"Scaling of {s.patch}: every amplifier under {s.headroom_v:g} V "
             "(peaks from a run with ideal amplifiers)", ""]
    w = max([len(r.name) for r in s.rows] + [12])
    lines.append(f"{'scale factor':<{w}}  {'unit':<12} {'old':>10} {'new':>10}  read by")
    for r in s.rows:
        mark = "" if r.old == r.new else "  *"
        lines.append(f"{r.name:<{w}}  {r.unit:<12} {_fmt(r.old):>10} {_fmt(r.new):>10}  "
                     f"{', '.join(r.reads) or '-'}{mark}")
    lines += ["", f"{'amplifier':<10} {'peak, V':>9} {'new peak, V':>12}  scale factors (V ∝ α^-e)"]
    for a in sorted(s.peaks_v, key=lambda k: (len(k), k)):
        if s.peaks_v[a] < 1e-3:
            continue
        e = s.exponents.get(a)
        new = s.new_peaks_v.get(a, s.peaks_v[a]) if e else s.peaks_v[a]
        over = "  over 50 V" if s.peaks_v[a] > LINEAR_RANGE_V else ""
        desc = ", ".join(f"{n}^{_fmt(x)}" for n, x in e.items()) if e else "none (not scaled)"
        lines.append(f"{a:<10} {s.peaks_v[a]:>9.2f} {new:>12.2f}  {desc}{over}")
    lines += ["", f"{'pot':<8} {'old':>8} {'new':>8}"]
    for k in s.pots_old:
        o, n = s.pots_old[k], s.pots_new[k]
        lines.append(f"{k:<8} {o:>8.4f} {n:>8.4f}" + ("" if abs(o - n) < 5e-5 else "  *"))
    if s.gains:
        lines += ["", "gains changed: " + ", ".join(f"{g} {_fmt(a)} -> {_fmt(b)}"
                                                  for g, (a, b) in s.gains.items())]
    lines += [f"note: {n}" for n in s.notes]
    lines += ["", "settings: " + " ".join(f"--set {k}=\"{v}\"" for k, v in s.settings.items())]
    return "\n".join(lines)


def rewrite_patch(patch: Patch | str, s: Scaling, path: Path | None = None) -> str:
    """The patch's file (``path``, or the library's) with the new scale factors and
    gains: a patch of its own, which loads and runs like the original."""
    if path is None:
        from ..engine.patch import library_path
        path = library_path(_load(patch).id)
    text = path.read_text(encoding="utf-8")
    values = {r.name: f"{_fmt(r.new)} {r.unit}" for r in s.rows if r.old != r.new}
    gains = {g: _fmt(b) for g, (_, b) in s.gains.items()}
    text = _set_in_section(text, "scale", values, table=False)
    text = _set_in_section(text, "parameters", {**s.point, **gains}, table=True)
    note = (f"# Rescaled by 'beac scale' (headroom {s.headroom_v:g} V): "
            + "; ".join(f"{k} = {v}" for k, v in {**s.point, **values, **gains}.items())
            + "\n")
    return note + text


def _set_in_section(text: str, section: str, values: dict[str, str], *, table: bool) -> str:
    if not values:
        return text
    lines = text.splitlines(keepends=True)
    start = next((i for i, ln in enumerate(lines) if ln.strip() == f"[{section}]"), None)
    if start is None:
        lines += [f"\n[{section}]\n"]
        start = len(lines) - 1
    end = next((i for i in range(start + 1, len(lines)) if lines[i].lstrip().startswith("[")),
               len(lines))
    todo = dict(values)
    for i in range(start + 1, end):
        m = re.match(r"^(\s*)([A-Za-z_][A-Za-z0-9_]*)(\s*=\s*)(.*)$", lines[i].rstrip("\n"))
        if not m or m.group(2) not in todo:
            continue
        name = m.group(2)
        if table:
            new = f'value = "{todo.pop(name)}"'
            rest = re.sub(r'value\s*=\s*"[^"]*"', new, m.group(4), count=1)
            lines[i] = f"{m.group(1)}{name}{m.group(3)}{rest}\n"
        else:
            lines[i] = f'{m.group(1)}{name}{m.group(3)}"{todo.pop(name)}"\n'
    extra = [(f'{k} = {{ value = "{v}", meaning = "set by beac scale" }}\n' if table
              else f'{k} = "{v}"\n') for k, v in todo.items()]
    lines[end:end] = extra
    return "".join(lines)


# --- a sweep's point ------------------------------------------------------------------------

_EXPONENTS: dict[int, dict[str, dict[str, float]]] = {}
"""Per compiled network (a worker keeps its networks): how its volts follow its factors."""


_LAST: dict[int, Scaling] = {}
"""Per compiled network: the last scaling chosen (tried first on the next point)."""


def needs_rescaling(result: dict[str, Any]) -> bool:
    """An overloaded point, or a runaway one that clipped first (the clip may be the cause)."""
    met = result.get("metrics") or {}
    state = result.get("state")
    return state == "overloaded" or (state == "runaway" and bool(met.get("overloads_in_cycles")))


def rescale_point(patch: Patch, net: Network, assignments: dict[str, Any], until: float,
                  result: dict[str, Any], run: Any, *, rtol: float | None = None,
                  headroom_v: float = DEFAULT_HEADROOM_V,
                  advance: Advance = _in_one_call) -> dict[str, Any]:
    """A sweep point's result with ``--autoscale``: rescaled and run again if it overloaded.

    ``run(assignments)`` runs the point as the sweep does; the result says which scaling
    it used (``scaling``) and what the patch as written gave (``unscaled``).  The scaling
    chosen for the previous rescaled point of this worker is tried first and kept if the
    point then runs without overload; otherwise the point is measured and scaled afresh."""
    if not needs_rescaling(result):
        return {**result, "scaling": "as patched"}
    before = {"state": result.get("state"),
              "frequency_cpm": (result.get("metrics") or {}).get("frequency_cpm"),
              "overloaded_amplifiers": (result.get("metrics") or {}).get(
                  "overloaded_amplifiers")}
    last = _LAST.get(id(net))
    if last is not None:
        # the scaling found for an earlier point of this sweep, tried first: neighbours
        # of a grid mostly need the same one, and a rerun costs less than a measurement
        try:
            again = run({**assignments, **last.settings})
        except (SettingError, PatchError):   # e.g. a pot of that scaling past its end here
            again = None
        if again is not None and not needs_rescaling(again) and again.get("state") != "runaway":
            return {**again, "scaling": last.label(), "scale_settings": last.settings,
                    "unscaled": before}
    try:
        s = choose(patch, assignments, until=until, headroom_v=headroom_v,
                   exps=_EXPONENTS.get(id(net)), net=net, rtol=rtol, advance=advance)
    except NoScaling as exc:
        # the ideal machine halts too: it is the machine that runs away, not the scaling
        return {**result, "state": "runaway", "scaling": f"none ({exc.message})",
                "unscaled": before}
    _EXPONENTS.setdefault(id(net), s.exponents)
    _LAST[id(net)] = s
    again = run({**assignments, **s.settings})
    return {**again, "scaling": s.label(), "scale_settings": s.settings, "unscaled": before}
