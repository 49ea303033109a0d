"""The kernel computes without Python's global lock.

A server runs each session's chunk in a thread (``asyncio.to_thread``); while the kernel
holds the lock, the event loop serves no one, and two sessions share one core.  These
tests check that other Python code runs while a chunk is computed, and that machines
computed at the same time in several threads give what they give one after the other,
bit for bit (each machine's arrays are its own).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from beac.engine import codegen
from beac.engine.compile import compile_patch
from beac.engine.integrate import SolverOptions
from beac.engine.machine import Machine
from beac.engine.patch import load_patch


def _kernel(choice: str, pid: str):
    return codegen.load(compile_patch(load_patch(pid))) if choice == "generated" else choice


@pytest.mark.parametrize("choice", ["interpreter", "generated"])
def test_other_threads_run_while_a_chunk_is_computed(choice: str) -> None:
    """fig20's gas spring logs no event, so 1000 s of computer time at rtol 1e-12 is one
    kernel call of a fraction of a second.  Holding the lock, it would let the other
    thread run only before and after it; without, the other thread runs all through it."""
    m = Machine("fig20_gas_spring", kernel=_kernel(choice, "fig20_gas_spring"),
                options=SolverOptions(rtol=1e-12, atol=1e-12, sample_dt=1e9))
    m.run_until(0.5)                     # compiled or loaded, and started
    stamps: list[float] = []
    stop = threading.Event()

    def other() -> None:
        while not stop.is_set():
            stamps.append(time.perf_counter())
            time.sleep(0.001)

    th = threading.Thread(target=other)
    th.start()
    try:
        t0 = time.perf_counter()
        ch = m.run_until(1000.0)
        t1 = time.perf_counter()
    finally:
        stop.set()
        th.join()
    assert ch.status == "ok" and len(ch.events) == 0
    assert m.sim.stats["steps"] > 10_000          # the call is long enough to tell
    lo, hi = t0 + 0.25 * (t1 - t0), t1 - 0.25 * (t1 - t0)
    assert sum(lo < s < hi for s in stamps) > 0, \
        "no other thread ran in the middle half of the kernel call"


@pytest.mark.parametrize("choice", ["interpreter", "generated"])
def test_machines_computed_at_once_in_threads_give_what_they_give_in_turn(choice: str) -> None:
    """Four pescara machines at four fuel energies (eq. 15.3.2's fuel term), 3 s of the real
    machine each: computed in four threads at once, then one after the other."""
    kern = _kernel(choice, "pescara")
    fuels = (38000, 41000, 44000, 47000)

    def run(fuel: float):
        m = Machine("pescara", assignments={"fuel_energy": fuel}, kernel=kern,
                    options=SolverOptions(rtol=1e-6, atol=1e-6, sample_dt=0.5))
        ch = m.run_until(3.0 * m.alpha_t)
        return ch, m.sim.stats

    together: dict[float, tuple] = {}
    threads = [threading.Thread(target=lambda f=f: together.__setitem__(f, run(f)))
               for f in fuels]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for f in fuels:
        (a, sa), (b, sb) = together[f], run(f)
        assert a.status == b.status == "ok"
        assert sa == sb
        assert np.array_equal(a.times, b.times) and np.array_equal(a.values, b.values)
        assert np.array_equal(a.state, b.state)
        assert np.array_equal(a.events.times, b.events.times)
        assert np.array_equal(a.events.signals, b.events.signals)
    # the four settings gave four different runs (the comparison is not of one run)
    assert len({together[f][0].state.tobytes() for f in fuels}) == len(fuels)
