"""One batch run of a patch: what ``beac run`` prints and the API returns."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..engine.compile import Settings
from ..engine.errors import SettingError
from ..engine.integrate import MAX_DURATION, Chunk
from ..engine.machine import Machine, options_for
from ..engine.patch import Patch, load_patch
from . import metrics as _metrics


@dataclass
class RunResult:
    machine: Machine
    chunk: Chunk
    until: float

    @property
    def times(self) -> np.ndarray:
        return self.chunk.times

    def channel(self, name: str) -> np.ndarray:
        return self.machine.physical(self.chunk.values, name)

    def channel_volts(self, name: str) -> np.ndarray:
        return self.chunk.values[:, self.machine.channels[name].signal]

    def metrics(self) -> dict[str, Any]:
        m = self.machine
        chans = _Channels(self)
        units = {n: c.unit for n, c in m.channels.items()}
        return _metrics.compute(m.patch.metrics, self.times, chans, units, self.chunk.events,
                                m.alpha_t, m.patch.source, run=self)

    def to_json(self) -> dict[str, Any]:
        m = self.machine
        final_v = m.sim.signals()
        ns = m.net.namespace(m.settings)
        params = {}
        for name in m.patch.parameters:
            q = ns[name]
            params[name] = f"{q:~g}" if hasattr(q, "units") else q
        overloads = [e.to_dict() for e in self.chunk.events if e.kind == "overload"]
        return {
            "patch": m.patch.id,
            "title": m.patch.title,
            "status": self.chunk.status,
            "message": self.chunk.message,
            "until_computer_s": self.chunk.t1,
            "until_real_s": self.chunk.t1 / m.alpha_t,
            "alpha_t": m.alpha_t,
            "settings": {
                "pots": m.pot_values(),
                "parameters": params,
                "hardware_errors": {eid: f for eid, f in m.net.error_values(m.settings).items()
                                    if any(v != 0 for v in f.values())},
            },
            "final": {
                "volts": {eid: float(final_v[i]) for eid, i in m.net.signal_index.items()
                          if eid != "0"},
                "channels": {n: {"value": float(final_v[c.signal] * c.factor), "unit": c.unit}
                             for n, c in m.channels.items()},
                "relays": m.relays,
            },
            "overloads": overloads,
            "lamps": {k: v for k, v in m.lamps.items() if v is not None},
            "events": len(self.chunk.events),
            "metrics": self.metrics(),
            "solver": m.sim.stats,
        }


def duration_from(patch: Patch, until: float | None, until_real: float | None,
                  alpha_t: float, *, cap: tuple[float, str] | None = None) -> float:
    """The duration in computer seconds, from ``until``, ``until_real`` or the patch's
    [run]; checked, and held to ``cap`` (seconds, and what the cap is, for the message)
    when it is lower than the engine's own ``MAX_DURATION``."""
    if until is not None and until_real is not None:
        raise SettingError("give --until (computer time) or --until-real, not both",
                           field="until")
    if until_real is not None:
        until = until_real * alpha_t
    if until is None:
        until = float(patch.run.get("until", 10.0))
    if isinstance(until, bool) or not isinstance(until, int | float) or not math.isfinite(until):
        raise SettingError(f"duration {until!r} is not a finite number", field="until")
    if until <= 0:
        raise SettingError(f"duration must be positive, got {until:g} s", field="until")
    limit, what = (cap if cap is not None and cap[0] < MAX_DURATION
                   else (MAX_DURATION, " allowed"))
    if until > limit:
        raise SettingError(f"duration {until:g} s of computer time is more than the "
                           f"{limit:g} s{what}", field="until")
    return float(until)


def run_patch(patch: Patch | str, assignments: dict[str, Any] | None = None, *,
              until: float | None = None, until_real: float | None = None,
              settings: Settings | None = None, sample_dt: float | None = None,
              rtol: float | None = None) -> RunResult:
    """Run a patch from RESET; ``rtol`` (also used as atol) overrides the patch's [run]."""
    p = patch if isinstance(patch, Patch) else load_patch(patch)
    opts = options_for(p, rtol=rtol, atol=rtol, sample_dt=sample_dt)
    # the machine is built with its settings, so that initial conditions that depend on
    # them (P_b0, x_start, ...) are set before the run starts
    m = Machine(p, settings, opts, assignments=assignments)
    t_end = duration_from(m.patch, until, until_real, m.alpha_t)
    chunk = m.run_until(t_end)
    return RunResult(m, chunk, t_end)


class _Channels(Mapping[str, np.ndarray]):
    """A run's channels in physical units, each worked out when a metric reads it (a
    sweep point's free-piston metrics read events only)."""

    def __init__(self, run: RunResult) -> None:
        self._run = run
        self._names = run.machine.channels

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._names:
            raise KeyError(name)
        return self._run.channel(name)

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)
