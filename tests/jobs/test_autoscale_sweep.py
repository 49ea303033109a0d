"""``beac sweep --autoscale`` (issue 15, item 3): a map of the machine, not of the
computer's scaling.  Every steady point is held to the digital reference."""

from __future__ import annotations

import pytest

from beac.analysis.reference import FreePistonData, run_reference
from beac.engine.machine import Machine
from beac.jobs import tables
from beac.jobs.points import run_batch

FUELS = [40000, 42000, 44000, 46000, 48000, 50000, 52000]
GEOMETRY = ("frequency_cpm", "stroke_in", "engine_clearance_in", "compressor_clearance_in",
            "bounce_clearance_in")


def _points(autoscale: bool) -> list[dict]:
    task = {"patch": "pescara", "settings": {}, "until": 1200.0, "autoscale": autoscale,
            "points": [(i, {"fuel_energy": f"{f} ft*lbf"}) for i, f in enumerate(FUELS)]}
    return [{"idx": i, "status": st, "params": {"fuel_energy": f"{FUELS[i]} ft*lbf"},
             "result": res} for i, st, res in run_batch(task)]


@pytest.fixture(scope="module")
def swept() -> tuple[list[dict], list[dict]]:
    return _points(False), _points(True)


def test_autoscaled_sweep_has_no_overloaded_point_and_matches_the_reference(swept) -> None:
    plain, auto = swept
    assert [p["result"]["state"] for p in plain].count("overloaded") >= 3   # 46,000 and up
    job = {"request": {"patch": "pescara", "grid": {"fuel_energy": {}}}}
    cols, rows = tables.rows(job, auto)
    assert "scaling" in cols
    assert all(r["state"] != "overloaded" for r in rows)
    for r, f in zip(rows, FUELS, strict=True):
        m = Machine("pescara", mode="RESET")
        m.assign({"fuel_energy": f"{f} ft*lbf"})
        d = FreePistonData.from_namespace(m.net.namespace(m.settings))
        ref = run_reference(d, 12.0).metrics(d)
        assert r["state"] == ref["state"] == "steady", f
        for k in GEOMETRY:
            assert r[k] == pytest.approx(ref[k], rel=1e-4), (f, k)
        # a point that did not overload keeps the patch's scaling
        if f <= 44000:
            assert r["scaling"] == "as patched"
        else:
            assert "alpha_PE" in r["scaling"]


def test_autoscale_leaves_points_that_did_not_overload_as_they_were(swept) -> None:
    plain, auto = swept
    for a, b in zip(plain, auto, strict=True):
        if a["result"]["state"] == "steady":
            assert b["result"]["metrics"]["frequency_cpm"] == \
                a["result"]["metrics"]["frequency_cpm"]
