"""The report as an engineering report (issue 15, item 5): the result first, the
fit to section 16 as its own column, the settings with their meanings at the end."""

from __future__ import annotations

import re

import pytest

from beac.analysis.runs import run_patch
from beac.report import document
from beac.report.figures import run_figure


@pytest.fixture(scope="module")
def overloaded_report() -> tuple[document.Report, str]:
    run = run_patch("pescara", {"fuel_energy": "46000 ft*lbf"}, until_real=12)
    rep = document.build(run, fit=True)
    return rep, document.to_html(rep)


def test_the_report_leads_with_the_result_and_says_what_overloaded(overloaded_report) -> None:
    rep, page = overloaded_report
    heads = re.findall(r"<h2>(.*?)</h2>", page)
    assert heads[0] == "Result" and heads[1] == "Beside section 16"
    assert heads[-1] == "Settings"
    first = page[page.index("<h2>Result</h2>"):page.index("<h2>Beside section 16</h2>")]
    assert "OVERLOADED" in first and "A3: 51 V, clipped at 51 V" in first and "A14" in first
    # frequency to the digits that mean something, beside section 16's 600
    assert ">602.9<" in first and ">600<" in first


def test_the_fit_is_its_own_column_and_reaches_section_16(overloaded_report) -> None:
    rep, page = overloaded_report
    assert "fitted to section 16" in page
    comp = {c["key"]: c for c in rep.comparison}
    assert comp["frequency_cpm"]["fit"] == pytest.approx(600.0, rel=1e-4)
    assert comp["stroke_in"]["fit"] == pytest.approx(17.5, rel=1e-4)
    # not fitted: follows from c = 1.24 in and b = 21.14 in
    assert comp["compressor_clearance_in"]["fit"] == pytest.approx(2.34, abs=1e-3)
    # the work balance discrepancy (a percentage) is compared in points
    assert "points" in page and comp["discrepancy_pct"]["unit"] == "%"


def test_settings_carry_their_meanings(overloaded_report) -> None:
    _, page = overloaded_report
    settings = page[page.index("<h2>Settings</h2>"):]
    assert "fuel energy per cycle per side" in settings and "A_E α_PE/(M α_ẍ)" in settings


def test_the_recorder_shows_the_last_cycles() -> None:
    run = run_patch("pescara", until_real=6)
    fig = run_figure(run, "recorder")
    t = fig.data[0].x
    odc = [e.t for e in run.chunk.events if e.element == "Av" and e.kind == "comparator"
           and e.value < 0]
    period = odc[-1] - odc[-2]
    assert "last 4 cycles" in fig.layout.title.text
    assert (t[-1] - t[0]) == pytest.approx(4 * period, rel=0.02)
