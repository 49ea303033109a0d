"""``beac fit`` (issue 15, item 4): least squares on a run's metrics."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from beac.analysis import fit
from beac.analysis.runs import run_patch
from beac.engine.errors import BeacError

ROOT = Path(__file__).resolve().parents[2]


def test_fit_recovers_the_settings_a_run_was_made_with() -> None:
    # the targets are what a run at 43,000 ft·lb and 310 psia gave; the fit starts at the
    # patch's own 44,000 ft·lb and 293 psia and knows neither
    m = run_patch("pescara", {"fuel_energy": "43000 ft*lbf", "P_b0": "310 psi"},
                  until_real=10).metrics()
    r = fit.fit("pescara", {"frequency_cpm": m["frequency_cpm"], "stroke_in": m["stroke_in"]},
                {"fuel_energy": (40000, 47000), "P_b0": (260, 330)}, until_real=10)
    assert r.state == "steady"
    assert r.settings["fuel_energy"] == pytest.approx(43000, rel=5e-3)
    assert r.settings["P_b0"] == pytest.approx(310, rel=5e-3)
    assert r.units == {"fuel_energy": "ft*lbf", "P_b0": "psi"}


def test_the_thesis_table_is_reached_and_its_unfitted_clearances_follow() -> None:
    # section 16: 600 cycles/min, 17.5 in stroke, 1.10 in engine clearance
    r = fit.fit("pescara", {"frequency_cpm": 600.0, "stroke_in": 17.5,
                            "engine_clearance_in": 1.10},
                {"fuel_energy": (35000, 60000), "P_b0": (200, 400), "P_t": (40, 100)},
                until_real=10)
    for k, v in r.targets.items():
        assert r.achieved[k] == pytest.approx(v, rel=1e-4), k
    # not fitted: the compressor and bounce clearances (printed 2.33 and 2.54 in); with
    # c = 1.24 in and b = 21.14 in they follow from the stroke and the engine clearance
    assert r.metrics["compressor_clearance_in"] == pytest.approx(1.10 + 1.24, abs=1e-3)
    assert r.metrics["bounce_clearance_in"] == pytest.approx(21.14 - 18.6, abs=1e-3)
    assert abs(r.metrics["compressor_clearance_in"] - 2.33) < 0.02
    assert 40000 < r.settings["fuel_energy"] < 50000


@pytest.mark.parametrize(("args", "needle"), [
    (["--target", "speed=600", "--vary", "fuel_energy=40000:46000"], "speed"),
    (["--target", "frequency_cpm=600", "--vary", "fuel=40000:46000"], "fuel"),
    (["--target", "frequency_cpm=600", "--vary", "fuel_energy=46000:40000"], "empty"),
    (["--target", "frequency_cpm=600", "--vary", "fuel_energy=46000:46000"], "empty"),
    (["--target", "state=1", "--vary", "fuel_energy=40000:46000"], "not a metric"),
    (["--target", "frequency_cpm=fast", "--vary", "fuel_energy=40000:46000"], "not a number"),
    (["--vary", "fuel_energy=40000:46000"], "--target"),
])
def test_fit_bad_input_is_one_line_naming_it(args: list[str], needle: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "beac.cli", "fit", "pescara", *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr


def test_parse_vary_and_target() -> None:
    assert fit.parse_vary("P_b0=250:330") == ("P_b0", (250.0, 330.0))
    assert fit.parse_target("stroke_in=17.5") == ("stroke_in", 17.5)
    with pytest.raises(BeacError, match="LO:HI"):
        fit.parse_vary("P_b0=250")
