"""The event log of a chunk (``integrate.EventLog``): arrays from the kernel, objects on
demand.

The reference each test checks against is a run the log does not shape: the same
machine run without a filter, in one call, or with the kernel's event buffer at its
usual size.  pescara (Fig. 27) switches about twenty times a cycle (the comparators
Aic, Av, A6 and A13 with their relays, and A7's limiter at P_i and P_d, section 15),
so its first real second logs about two hundred events.
"""

from __future__ import annotations

import numpy as np
import pytest

from beac.engine.elements import LINEAR_RANGE_V
from beac.engine.integrate import EventLog, SolverOptions
from beac.engine.machine import Machine
from beac.jobs.points import _join

REAL_S = 1.0


def _machine() -> Machine:
    return Machine("pescara", options=SolverOptions(sample_dt=0.05), kernel="interpreter")


def _rows(events) -> list[tuple[float, str, str, int]]:
    return [(e.t, e.kind, e.element, e.value) for e in events]


@pytest.fixture(scope="module")
def whole():
    m = _machine()
    return m, m.run_until(REAL_S * m.alpha_t)


@pytest.mark.parametrize("fuel", [None, "50000 ft*lbf"])
def test_a_sweep_point_keeps_the_events_its_metrics_read(whole, fuel: str | None) -> None:
    """With ``event_elements`` set, a chunk keeps exactly those elements' events, every
    overload, and every glow-tube clip; every event still happens (same states).  At
    50,000 ft·lb the engine pressure's amplifier clips at 51 V every cycle (section 15)."""
    keep = frozenset({"A7", "Rp"})
    if fuel is None:
        m0, ch0 = whole
    else:
        m0 = _machine()
        m0.assign({"fuel_energy": fuel})
        ch0 = m0.run_until(REAL_S * m0.alpha_t)
    m = _machine()
    if fuel is not None:
        m.assign({"fuel_energy": fuel})
    m.sim.event_elements = keep
    ch = m.run_until(REAL_S * m.alpha_t)
    sig = m.net.signal_index

    def clip(e) -> bool:
        return (e.kind.startswith("limit") and e.element in sig
                and abs(e.signals[sig[e.element]]) >= LINEAR_RANGE_V)

    expected = [e for e in ch0.events
                if e.element in keep or e.kind in ("overload", "overload_end") or clip(e)]
    assert len(expected) < len(ch0.events)
    assert {e.element for e in expected} >= {"A7", "Rp"}
    if fuel is not None:
        assert any(clip(e) and e.element not in keep for e in expected)
    assert _rows(ch.events) == _rows(expected)
    for a, b in zip(ch.events, expected, strict=True):
        assert np.array_equal(a.signals, b.signals)
    assert np.array_equal(ch.state, ch0.state)


def test_events_past_the_kernel_buffer_go_on_in_the_next_call(whole, monkeypatch) -> None:
    """A chunk whose events overflow the kernel's buffer calls the kernel again: the
    events, their snapshots and the states are the same as with a buffer that holds
    them all."""
    m0, ch0 = whole
    assert len(ch0.events) > 150                         # several calls of 32
    monkeypatch.setattr(type(m0.sim), "EVENT_CAP", 96)   # a call stops after 32 events
    m = _machine()
    ch = m.run_until(REAL_S * m.alpha_t)
    assert _rows(ch.events) == _rows(ch0.events)
    assert np.array_equal(ch.events.signals, ch0.events.signals)
    assert np.array_equal(ch.values, ch0.values)
    assert np.array_equal(ch.state, ch0.state)


def test_the_logs_of_chunks_join_into_the_log_of_one_run(whole) -> None:
    m0, ch0 = whole
    m = _machine()
    T = REAL_S * m.alpha_t
    chunks = [m.run_until(T * (k + 1) / 7) for k in range(7)]
    joined = _join(chunks, m.net.n_signals)
    assert isinstance(joined.events, EventLog)
    assert _rows(joined.events) == _rows(ch0.events)
    assert np.array_equal(joined.events.times, ch0.events.times)


def test_selections_answer_from_the_arrays(whole) -> None:
    """``select``/``mask`` pick what a filter over the Event objects picks, and a slice of
    the log is the slice of its events."""
    _, ch0 = whole
    log = ch0.events
    for kind, element in (("relay", None), (None, "A7"), ("comparator", ("Aic", "Av")),
                          ("limit_hi", "A7"), ("overload", "nonexistent")):
        wanted = [e for e in log
                  if (kind is None or e.kind == kind)
                  and (element is None or e.element in
                       ((element,) if isinstance(element, str) else element))]
        picked = log.select(kind=kind, element=element)
        assert _rows(picked) == _rows(wanted)
        assert int(log.mask(kind=kind, element=element).sum()) == len(wanted)
    assert _rows(log[10:20]) == _rows(list(log)[10:20])
    assert log[-1] == list(log)[-1]
    assert len(log.select(kind="relay")) == sum(1 for e in log if e.kind == "relay") > 0
