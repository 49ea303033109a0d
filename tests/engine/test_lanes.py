"""Lanes: several machines of one network advanced by one kernel call (issue 17, item 5).

A lane is its simulation's own ``advance`` on its own rows of the lanes' arrays, so the
reference for each lane is the same machine run alone (itself checked against closed
forms and an independent solver elsewhere): states, samples, event times and the
signals snapshotted at each event must be equal bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from beac.engine import integrate
from beac.engine import kernel as K
from beac.engine.compile import parse_assignments
from beac.engine.errors import SettingError
from beac.engine.integrate import REUSE_BYTES, Chunk, Lanes, Simulation, _outputs
from beac.engine.machine import Machine, options_for
from beac.jobs import points


def _machines(patch: str, settings: list[dict], *, sample_dt: float | None = None,
              rtol: float = 1e-7) -> list[Machine]:
    first = Machine(patch)
    out = []
    for s in settings:
        o = options_for(first.patch, rtol=rtol, atol=rtol)
        if sample_dt is not None:
            o.sample_dt = sample_dt
        out.append(Machine(first.patch, parse_assignments(s, first.net), o, network=first.net))
    return out


def _joined(chunks: list[Chunk]) -> tuple[np.ndarray, ...]:
    return (np.concatenate([c.times for c in chunks]),
            np.concatenate([c.values for c in chunks]),
            np.concatenate([c.events.times for c in chunks]),
            np.concatenate([c.events.signals for c in chunks]))


def _same(a: tuple[np.ndarray, ...], b: tuple[np.ndarray, ...]) -> None:
    for x, y in zip(a, b, strict=True):
        assert x.shape == y.shape and np.array_equal(x, y)


CASES = [
    # pescara at three fuel energies and two bounce pressures (Eqs. 43-49 of the thesis)
    ("pescara", [{"fuel_energy": f, "P_b0": p} for f in (36000, 44000, 48000)
                 for p in (270, 310)], 40.0),
    # the mass-spring of Fig. 6 at three pot settings: three frequencies at once
    ("fig06_mass_spring", [{}, {"P3": 0.3}, {"P3": 0.8}], 9.0),
    # the relay driver of Fig. 25: lanes switching their relays at their own times
    ("fig25_relay_driver", [{}, {"eps": "6 V"}], 7.0),
]


@pytest.mark.parametrize(("patch", "settings", "until"), CASES,
                         ids=[c[0] for c in CASES])
def test_each_lane_is_its_machine_run_alone_bit_for_bit(patch: str, settings: list[dict],
                                                         until: float) -> None:
    alone = [m.run_until(until) for m in _machines(patch, settings)]
    ms = _machines(patch, settings)
    lanes = Lanes([m.sim for m in ms])
    ends = [until * 0.13, until * 0.5, until]           # chunk ends fall inside steps
    got = [lanes.advance(t) for t in ends]
    for k, a in enumerate(alone):
        chunks = [g[k] for g in got]
        assert all(c is not None and c.status == "ok" for c in chunks)
        _same(_joined(chunks), _joined([a]))
        assert np.array_equal(chunks[-1].state, a.state)
        assert ms[k].t == until
    # the lanes ran different solutions (else the test would prove little)
    assert len({a.values.tobytes() for a in alone}) == len(alone)
    # a lane's machine goes on alone afterwards, as it would have
    more = _machines(patch, settings[:1])[0].run_until(until * 1.5)
    rest = ms[0].run_until(until * 1.5)
    _same(_joined([g[0] for g in got] + [rest]), _joined([more]))


def test_the_lanes_steps_are_the_single_runs_steps() -> None:
    settings = [{"fuel_energy": 40000}, {"fuel_energy": 46000}]
    alone = _machines("pescara", settings)
    for m in alone:
        m.run_until(30.0)
    ms = _machines("pescara", settings)
    Lanes([m.sim for m in ms]).advance(30.0)
    assert [m.sim.stats for m in ms] == [m.sim.stats for m in alone]
    assert ms[0].sim.stats["steps"] > 50


def test_a_lane_that_halts_stops_alone_and_the_others_run_on() -> None:
    # at 80,000 ft·lbf the piston reaches the head and the divider's divisor reaches zero
    # (tests/engine/test_overloads.py): that lane halts, the other two run to the end
    settings = [{"fuel_energy": 44000}, {"fuel_energy": 80000}, {"fuel_energy": 40000}]
    until = 600.0
    alone = [m.run_until(until) for m in _machines("pescara", settings, sample_dt=until)]
    assert [a.status for a in alone] == ["ok", "halted", "ok"]
    ms = _machines("pescara", settings, sample_dt=until)
    lanes = Lanes([m.sim for m in ms])
    first = lanes.advance(until)
    for a, c in zip(alone, first, strict=True):
        assert c is not None and (c.status, c.message, c.t1) == (a.status, a.message, a.t1)
        _same(_joined([c]), _joined([a]))
    assert "divisor" in first[1].message
    # next time the halted lane is left out (alone it would refuse to run)
    again = lanes.advance(until + 10.0)
    assert again[1] is None and again[0] is not None and again[2] is not None


def test_a_kernel_without_the_lanes_entry_runs_each_lane_on_its_own(monkeypatch) -> None:
    settings = [{"P3": 0.2}, {"P3": 0.9}]
    alone = [m.run_until(5.0) for m in _machines("fig06_mass_spring", settings)]
    ms = _machines("fig06_mass_spring", settings)
    lanes = Lanes([m.sim for m in ms])
    monkeypatch.setattr(Lanes, "_kernel", lambda self: None)   # (a first-tier kernel)
    for a, c in zip(alone, lanes.advance(5.0), strict=True):
        _same(_joined([c]), _joined([a]))


def test_lanes_refuse_machines_of_different_networks_or_options() -> None:
    a = _machines("fig06_mass_spring", [{}])[0]
    with pytest.raises(ValueError, match="one network"):
        Lanes([a.sim, Machine("fig09_isentropic").sim])
    b = _machines("fig06_mass_spring", [{}], rtol=1e-9)[0]
    b.sim.net = a.sim.net
    with pytest.raises(ValueError, match="one set of solver options"):
        Lanes([a.sim, b.sim])
    with pytest.raises(ValueError, match="at least one"):
        Lanes([])


def test_the_kernel_leaves_a_lane_not_asked_to_run_untouched() -> None:
    ms = _machines("fig06_mass_spring", [{}, {"P3": 0.4}])
    lanes = Lanes([m.sim for m in ms])
    before = [a.copy() for a in lanes.state]
    net = ms[0].net
    out = _outputs(net, (2,), 4, 256)
    res = np.array([[0, 0, K.ST_DONE], [0, 0, K.ST_GO]], np.int64)
    K.advance_lanes((net.ops, net.args, net.seq, net.guards, net.relays),
                    np.stack([m.sim.p for m in ms]),
                    K.DOP_TAB, lanes.state, out, 0.5, 1.0, 1e-7, 1e-7, np.inf, res)
    assert all(np.array_equal(b[0], a[0], equal_nan=True)
               for a, b in zip(lanes.state, before, strict=True))
    assert lanes.state[8][1][K.F_T] > 0.0 == before[8][1][K.F_T]     # lane 1 moved
    assert res[1, 2] == K.ST_DONE and res[0, 2] == K.ST_DONE


# -- a sweep's points in lanes (beac.jobs.points) -------------------------------------------

def test_a_group_of_points_gives_each_point_its_single_run_result() -> None:
    patch, net = points.compiled("pescara", None)
    params = [{"fuel_energy": f, "P_b0": p} for f in (38000, 42000, 46000) for p in (280, 300)]
    until = 320.0
    alone = [points.run_point(patch, net, a, until, rtol=1e-6) for a in params]
    grouped = points.run_lanes(patch, net, params, until, rtol=1e-6)
    for a, g in zip(alone, grouped, strict=True):
        assert isinstance(g, dict)
        assert (g["metrics"], g["steps"], g["state"]) == (a["metrics"], a["steps"], a["state"])
    # thirty cycles: the free-piston metrics are there to compare
    assert all(a["metrics"]["frequency_cpm"] for a in alone)


def test_a_refused_point_gets_its_error_and_the_others_run() -> None:
    patch, net = points.compiled("fig06_mass_spring", None)
    got = points.run_lanes(patch, net, [{}, {"P3": 1.7}, {"P3": 0.5}], 2.0)
    assert isinstance(got[1], SettingError) and "P3" in str(got[1])
    assert isinstance(got[0], dict) and isinstance(got[2], dict)
    assert got[2]["metrics"] == points.run_point(patch, net, {"P3": 0.5}, 2.0)["metrics"]


def test_points_past_their_wall_time_together_go_on_alone_and_time_out_as_alone() -> None:
    # wall_s = 0: the group passes it after its first slice; each point then goes on
    # alone, and alone passes it too: each fails as run_point fails it
    patch, net = points.compiled("pescara", None)
    params = [{"fuel_energy": 40000}, {"fuel_energy": 45000}]
    with pytest.raises(points.PointTimeout) as alone:
        points.run_point(patch, net, params[0], 320.0, wall_s=0.0)
    got = points.run_lanes(patch, net, params, 320.0, wall_s=0.0)
    assert all(isinstance(g, points.PointTimeout) for g in got)
    assert str(got[0]).split(" (it reached")[0] == str(alone.value).split(" (it reached")[0]


def test_a_batch_runs_its_points_in_lanes_and_its_table_is_the_single_runs() -> None:
    params = [{"fuel_energy": 36000 + 1000 * i} for i in range(11)]   # a group of 8, then 3
    task = {"patch": "pescara", "until": 160.0, "rtol": 1e-6,
            "points": list(enumerate(params))}
    assert points.lanes_for(points.compiled("pescara", None)[1], 160.0, 160.0) == points.LANES
    patch, net = points.compiled("pescara", None)
    got = points.run_batch(task)
    assert [i for i, _, _ in got] == list(range(11))
    for (_, status, res), a in zip(got, params, strict=True):
        assert status == "done"
        assert res["metrics"] == points.run_point(patch, net, a, 160.0, rtol=1e-6)["metrics"]


def test_lanes_of_long_sampled_runs_are_fewer_and_their_buffers_fit_the_bound() -> None:
    _, net = points.compiled("pescara", None)
    n_est = int(60.0 / 0.001) + 2           # 60 s sampled every millisecond
    k = points.lanes_for(net, 60.0, 0.001)
    assert 1 < k < points.LANES

    def nbytes(lanes: int) -> int:          # the buffers Lanes.advance allocates
        return sum(a.nbytes for a in _outputs(net, (lanes,), n_est, Simulation.EVENT_CAP))
    assert nbytes(k) <= points.LANES_BYTES < nbytes(k + 1)
    # a point whose buffers alone pass the bound runs alone
    assert points.lanes_for(net, 2000.0, 0.001) == 1


def test_the_bundles_passed_have_the_types_the_entries_are_compiled_for() -> None:
    """``warm``/``warm_lanes`` compile for the types ``advance_types``/``lanes_types``
    state; a bundle of other types would be compiled again on a sweep's path."""
    from numba import typeof

    ms = _machines("fig06_mass_spring", [{}, {"P3": 0.4}])
    alone = typeof(ms[0].sim.b.arrays())
    lanes = Lanes([m.sim for m in ms])
    assert alone == K.advance_types()[2]
    assert typeof(lanes.state) == K.lanes_types()[3]
    assert typeof(ms[0].sim.b.arrays()) == alone          # a lane's rows, as a single run's


# -- output buffers kept by a thread (integrate._outputs) ----------------------------------

def _arrays(c: Chunk) -> tuple[np.ndarray, ...]:
    return (c.times, c.values, c.events.times, c.events.signals)


def _bundle_kept() -> tuple[np.ndarray, ...]:
    """The output bundle this thread keeps now (what its next call of the shape gets)."""
    return integrate._kept.bundle[1]


def test_a_chunk_keeps_its_arrays_when_the_next_call_reuses_the_buffers() -> None:
    """Two calls of one shape get the same output buffers: what the first returned was
    copied out of them, so the second leaves it as it was, and each chunk equals the same
    span of a machine run on its own."""
    _, net = points.compiled("fig23_friction", None)
    assert _outputs(net, (), 40, 64) is _outputs(net, (), 40, 64)    # (one bundle, kept)
    a, b = _machines("fig23_friction", [{}, {}], sample_dt=0.01)
    first = a.run_until(1.0)
    used = _bundle_kept()
    saved = [x.copy() for x in _arrays(first)]
    second = a.run_until(2.0)          # the same duration and sampling: the same bundle
    assert _bundle_kept() is used      # (so the second call wrote over the first's buffers)
    _same(_arrays(first), tuple(saved))
    b.run_until(1.0)
    _same(_arrays(second), _arrays(b.run_until(2.0)))
    assert len(first.events) > 0 and len(second.events) > 0


def test_lane_groups_keep_their_chunks_when_the_next_group_reuses_the_buffers() -> None:
    settings = [{"fuel_energy": f} for f in (36000, 40000, 44000, 48000)]
    ms = _machines("pescara", settings)
    got = Lanes([m.sim for m in ms[:2]]).advance(3.0)
    used = _bundle_kept()
    saved = [[x.copy() for x in _arrays(c)] for c in got]
    again = Lanes([m.sim for m in ms[2:]]).advance(3.0)      # a group of the same shape
    assert _bundle_kept() is used
    assert used[0].shape[0] == 2                              # (a lane group's bundle)
    for c, s in zip(got, saved, strict=True):
        _same(_arrays(c), tuple(s))
    for c, m in zip(got + again, _machines("pescara", settings), strict=True):
        _same(_arrays(c), _arrays(m.run_until(3.0)))


def test_a_large_bundle_is_not_kept() -> None:
    _, net = points.compiled("pescara", None)
    n_est = REUSE_BYTES // (8 * (1 + net.n_signals)) + 10          # past the bound
    big = _outputs(net, (), n_est, 16)
    assert sum(x.nbytes for x in big) > REUSE_BYTES
    assert _outputs(net, (), n_est, 16) is not big
