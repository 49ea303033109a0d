"""Automatic amplitude scaling, `beac scale` (issue 15, item 2).

Held to numbers from outside the scaler: the digital reference, the closed form
of the damped spring–mass system, and the unscaled run where it did not clip.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from beac.analysis import autoscale
from beac.analysis.reference import reference_for
from beac.analysis.runs import run_patch
from beac.engine.errors import BeacError

GEOMETRY = ("frequency_cpm", "stroke_in", "engine_clearance_in", "compressor_clearance_in",
            "bounce_clearance_in")
ROOT = Path(__file__).resolve().parents[2]


def test_series_is_1_2_5() -> None:
    assert [autoscale.series_at_least(x) for x in (0.3, 1, 1.01, 2.5, 60, 95.6, 501)] == \
        [0.5, 1, 2, 5, 100, 100, 1000]
    assert autoscale.series_next(100) == 200 and autoscale.series_next(0.5) == 1


@pytest.fixture(scope="module")
def scaled_46000(tmp_path_factory: pytest.TempPathFactory) -> tuple[autoscale.Scaling, Path]:
    out = tmp_path_factory.mktemp("scale") / "pescara_46000.toml"
    proc = subprocess.run([sys.executable, "-m", "beac.cli", "scale", "pescara", "--set",
                           "fuel_energy=46000 ft*lbf", "--until-real", "12", "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr
    # the worksheet: every scale factor with its old and new value, and the pots
    assert "alpha_PE" in proc.stdout and "P14.1" in proc.stdout and "over 50 V" in proc.stdout
    s = autoscale.choose("pescara", {"fuel_energy": "46000 ft*lbf"}, until_real=12)
    return s, out


def test_scale_at_46000_runs_without_overload_and_matches_the_reference(scaled_46000) -> None:
    s, out = scaled_46000
    # the engine pressure needs 60 psi/V x 63.7/40 at least: the series gives 100 psi/V
    row = {r.name: r for r in s.rows}
    assert row["alpha_PE"].new == 100 and row["alpha_xdd"].new == 200
    assert max(v for a, v in s.new_peaks_v.items() if a in s.exponents) <= 40.0
    res = run_patch(str(out), until_real=12)           # the written patch, as it stands
    m = res.metrics()
    assert m["state"] == "steady" and m["overloads_in_cycles"] == {}
    assert not any(res.machine.lamps.values())          # not even in the start-up
    ref, d = reference_for(res.machine, 12.0)
    r = ref.metrics(d)
    assert d.fuel == pytest.approx(46000.0)
    for k in GEOMETRY:
        assert m[k] == pytest.approx(r[k], rel=1e-4), k
    # the clipped computer's figure was 2.8 % off the machine's
    plain = run_patch("pescara", {"fuel_energy": "46000 ft*lbf"}, until_real=12).metrics()
    assert abs(plain["frequency_cpm"] / r["frequency_cpm"] - 1) > 0.02


def test_scale_moves_a_pot_that_would_leave_0_1_to_the_other_standard_gain(scaled_46000
                                                                          ) -> None:
    s, _ = scaled_46000
    # P5 = 10 k A_E α_PE α_ẋ/((k−1) n' α_t α_Qf) at α_PE = 100 psi/V would be 1.41
    assert s.gains == {"fuel_gain": (1.0, 10.0)}
    assert s.pots_new["P5"] == pytest.approx(
        10 * 1.4 * 0.979 * 14400 * 2 / (0.4 * 1.4 * 100 * 5000) / 10, rel=1e-9)
    assert all(0 <= v <= 1 for v in s.pots_new.values())


def test_rescaled_44000_equals_the_unscaled_run() -> None:
    a = {"fuel_energy": "44000 ft*lbf"}
    s = autoscale.choose("pescara", a, until_real=12)
    assert s.changed
    m0 = run_patch("pescara", a, until_real=12).metrics()
    m1 = run_patch("pescara", {**a, **s.settings}, until_real=12).metrics()
    assert m0["state"] == m1["state"] == "steady"
    for k in GEOMETRY:
        assert m1[k] == pytest.approx(m0[k], rel=1e-6), k


def test_rescaled_fig06_keeps_the_closed_form_trajectory() -> None:
    # ξ0 = 2 ft: ξ' needs 60 V at 0.2 ft/s/V, so the patch as written clips
    s = autoscale.choose("fig06_mass_spring", {"xi0": "2 ft"}, headroom_v=30)
    assert {r.name: r.new for r in s.rows} == {"alpha_xi": 0.1, "alpha_xid": 0.5}
    res = run_patch("fig06_mass_spring", {"xi0": "2 ft", **s.settings}, rtol=1e-12)
    assert not any(res.machine.lamps.values())
    t = res.times
    wd = math.sqrt((2 * math.pi) ** 2 - 0.2 ** 2)
    xi = 2.0 * np.exp(-0.2 * t) * (np.cos(wd * t) + 0.2 / wd * np.sin(wd * t))
    xid = -2.0 * np.exp(-0.2 * t) * (wd + 0.04 / wd) * np.sin(wd * t)
    assert np.max(np.abs(res.channel("xi") - xi)) <= 1e-9 * 2.0
    assert np.max(np.abs(res.channel("xid") - xid)) <= 1e-9 * np.max(np.abs(xid))
    # the volts did change: half of them for ξ
    assert np.max(np.abs(res.channel_volts("xi"))) == pytest.approx(20.0, rel=1e-9)


def test_scale_bad_input_names_the_field() -> None:
    with pytest.raises(BeacError, match="headroom"):
        autoscale.choose("fig06_mass_spring", headroom_v=80)
    with pytest.raises(BeacError, match="'fuel' is not a pot, parameter"):
        autoscale.choose("pescara", {"fuel": "1"})
    proc = subprocess.run([sys.executable, "-m", "beac.cli", "scale", "pescara",
                           "--headroom", "lots"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and "--headroom" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_a_channel_follows_the_scale_factor_a_setting_changes() -> None:
    """A recorder channel's factor is its scale factor in its unit per volt: pescara's x
    is alpha_x = 1/24 ft/V = 0.5 in/V as patched.  A machine whose settings change
    alpha_x reads x with the new factor; one whose settings change only other values
    (a sweep's fuel) keeps 0.5, however the machines before it were set."""
    from beac.engine.compile import compile_patch
    from beac.engine.machine import Machine
    from beac.engine.patch import load_runnable

    patch = load_runnable("pescara")
    net = compile_patch(patch)
    order = [{}, {"fuel_energy": "40000 ft*lbf"}, {"alpha_x": "0.05 ft/V"},
             {"fuel_energy": "42000 ft*lbf"}, {"alpha_x": "0.1 ft/V", "P_b0": "300 psi"},
             {"P_b0": "290 psi"}]
    want = [0.5, 0.5, 0.6, 0.5, 1.2, 0.5]
    got = [Machine(patch, network=net, assignments=a).channels["x"].factor for a in order]
    assert got == pytest.approx(want, rel=1e-14)
    # y is the same scale with the sign the patch gives it
    assert Machine(patch, network=net, assignments=order[2]).channels["y"].factor == \
        pytest.approx(-0.6, rel=1e-14)
