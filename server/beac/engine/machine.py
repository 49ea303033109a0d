"""The console's machine: a patch, its settings, and the RESET/OPERATE/HOLD switch.

:class:`Machine` is what a console session or a CLI run drives.  It keeps
the compiled network and the settings in force, and turns mode switches and
knob turns into calls on its :class:`~beac.engine.integrate.Simulation`:

* RESET holds every integrator at its initial condition, clears the overload
  lamps and puts computer time back to zero;
* OPERATE integrates;
* HOLD freezes every integrator where it is (computer time stands still).

Pots, physical parameters and hardware errors may change in any mode; in
OPERATE the change applies from the present computer time (the next chunk
boundary) without restarting the run.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from .compile import Channel, Network, Settings, compile_patch, parse_assignments
from .errors import SettingError
from .integrate import Chunk, EventLog, Simulation, SolverOptions
from .patch import Patch, load_patch

MODES = ("RESET", "OPERATE", "HOLD")


def options_for(patch: Patch, **overrides: Any) -> SolverOptions:
    run = patch.run
    o = SolverOptions(
        rtol=float(run.get("rtol", 1e-10)), atol=float(run.get("atol", 1e-10)),
        max_step=float(run.get("max_step", np.inf)), sample_dt=float(run.get("sample_dt", 0.01)))
    for k, v in overrides.items():
        if v is not None:
            setattr(o, k, float(v))
    o.validate()
    return o


def merged(base: Settings, change: Settings) -> Settings:
    """``base`` with ``change`` on top (a switch of every element's errors overrides each
    element's own switch, except the ones ``change`` gives too)."""
    new = base.copy()
    new.pots.update(change.pots)
    new.params.update(change.params)
    for eid, errs in change.errors.items():
        new.errors.setdefault(eid, {}).update(errs)
    if change.all_errors is not None:
        new.all_errors = change.all_errors
        for errs in new.errors.values():
            errs.pop("enabled", None)
        for eid, errs in change.errors.items():
            if "enabled" in errs:
                new.errors[eid]["enabled"] = errs["enabled"]
    if change.unclipped is not None:
        new.unclipped = change.unclipped
    return new


class Machine:
    """One simulated BEAC patched with one patch."""

    def __init__(self, patch: Patch | str | Path, settings: Settings | None = None,
                 options: SolverOptions | None = None, *, mode: str = "OPERATE",
                 network: Network | None = None, assignments: Mapping[str, Any] | None = None,
                 kernel: str | ModuleType | None = None) -> None:
        """``settings`` and then ``NAME=VALUE`` ``assignments`` (as :meth:`assign` reads
        them) are in force from the start: the machine is built once, in ``mode``, with
        its initial conditions under those settings.  ``kernel`` chooses the compiled code
        (see :class:`~beac.engine.integrate.Simulation`)."""
        if mode not in MODES:
            raise SettingError(f"mode must be one of {', '.join(MODES)}, got {mode!r}",
                               field="mode")
        self.patch = patch if isinstance(patch, Patch) else load_patch(patch)
        # a network compiled from this same patch may be shared (sweeps run many points)
        self.net: Network = network if network is not None else compile_patch(self.patch)
        self.settings = settings.copy() if settings else Settings()
        if assignments:
            self.settings = merged(self.settings, parse_assignments(assignments, self.net))
        self.options = options or options_for(self.patch)
        p = self.net.build_params(self.settings)
        self._channels = self.net.channels(self.settings)
        # a new simulation is a machine just RESET: t = 0, states at their ICs, lamps out
        self.sim = Simulation(self.net, p, self.options, kernel=kernel)
        self.mode = mode

    # -- settings --------------------------------------------------------------
    @property
    def alpha_t(self) -> float:
        return self.net.namespace(self.settings).alpha_t

    @property
    def channels(self) -> dict[str, Channel]:
        return self._channels

    def assign(self, items: Mapping[str, Any]) -> Settings:
        """Apply ``NAME=VALUE`` settings (pots, parameters, hardware errors)."""
        return self.apply(parse_assignments(items, self.net))

    def apply(self, change: Settings) -> Settings:
        new = merged(self.settings, change)
        p = self.net.build_params(new)          # validates before anything changes
        channels = self.net.channels(new)
        self.settings = new
        self._channels = channels
        if self.mode == "RESET":
            self.sim.p = p
            self.sim.reset()
        else:
            self.sim.set_params(p)
        return new

    def pot_values(self) -> dict[str, float]:
        return self.net.pot_values(self.settings)

    # -- modes -----------------------------------------------------------------
    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise SettingError(f"mode must be one of {', '.join(MODES)}, got {mode!r}",
                               field="mode")
        if mode == "RESET":
            self.sim.reset()
        elif mode == "OPERATE" and self.mode == "HOLD":
            # integrators were frozen: take up again from where they stand
            self.sim.set_params(self.sim.p)
        self.mode = mode

    @property
    def t(self) -> float:
        return self.sim.t

    @property
    def t_real(self) -> float:
        return self.sim.t / self.alpha_t

    def run_for(self, duration: float) -> Chunk:
        """Advance ``duration`` computer seconds (nothing moves unless OPERATE)."""
        if self.mode != "OPERATE":
            t = self.sim.t
            return Chunk(t, t, np.empty(0), np.empty((0, self.net.n_signals)),
                         EventLog.empty(self.net.n_signals), self.sim.state)
        return self.sim.advance(self.sim.t + duration)

    def run_until(self, t_end: float) -> Chunk:
        if self.mode != "OPERATE":
            return self.run_for(0.0)
        return self.sim.advance(t_end)

    # -- read-outs -------------------------------------------------------------
    def physical(self, values: np.ndarray, channel: str) -> np.ndarray:
        ch = self._channels[channel]
        return values[..., ch.signal] * ch.factor

    @property
    def lamps(self) -> dict[str, float | None]:
        return self.sim.lamps

    @property
    def relays(self) -> dict[str, bool]:
        return self.sim.relay_state
