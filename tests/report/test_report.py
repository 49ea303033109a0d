"""Figures, headless export and the report of a ``pescara`` run.

The report's numbers are checked against ``beac run pescara --json`` run as a
separate process; the PDF is opened page by page with poppler's pdftoppm.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from beac.analysis.runs import RunResult, run_patch
from beac.report import document
from beac.report.figures import figure_has_data, run_figure, run_figure_names
from beac.report.render import Renderer, RendererUnavailable, renderer

MAGIC = {"png": b"\x89PNG\r\n\x1a\n", "svg": b"<svg", "pdf": b"%PDF-"}


@pytest.fixture(scope="module")
def pescara() -> RunResult:
    return run_patch("pescara")


@pytest.fixture(scope="module")
def cli_json() -> dict:
    out = subprocess.run([sys.executable, "-m", "beac.cli", "run", "pescara", "--json"],
                         capture_output=True, text=True, check=True, timeout=300)
    return json.loads(out.stdout)


def test_the_thesis_figures_of_a_free_piston_run(pescara: RunResult) -> None:
    names = run_figure_names(pescara)
    assert names == ["P_E-x", "P_C-y", "P_b-z", "recorder"]
    eng = run_figure(pescara, "P_E-x")
    assert "Fig. 28" in eng.layout.title.text
    # drawn in volts of +P_E: the peak of the last cycles is the metric's peak pressure
    peak_v = max(eng.data[0].y)
    per_volt = abs(pescara.machine.channels["P_E"].factor)
    assert peak_v * per_volt == pytest.approx(
        pescara.metrics()["peak_engine_pressure_psia"], rel=1e-3)
    # physical axes opposite the volts, scaled by what a volt means
    assert eng.layout.yaxis2.range[1] == pytest.approx(eng.layout.yaxis.range[1] * per_volt)
    with pytest.raises(KeyError):
        run_figure(pescara, "P_E-nothing")


@pytest.mark.parametrize("fmt", ["png", "svg", "pdf"])
def test_export_each_format(pescara: RunResult, fmt: str) -> None:
    data = renderer().figure(run_figure(pescara, "P_E-x"), fmt)
    assert MAGIC[fmt] in data[:200]
    assert len(data) > 5000
    if fmt == "svg":
        # the trace is in the drawing: a path with many vertices
        paths = re.findall(rb'<path class="js-line" d="([^"]+)"', data)
        assert paths and max(p.count(b"L") for p in paths) > 100


def test_missing_chromium_gives_the_documented_error(pescara: RunResult,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BEAC_CHROMIUM", "/nonexistent/chromium")
    r = Renderer()
    with pytest.raises(RendererUnavailable, match=r"apt-get install chromium.*BEAC_CHROMIUM"):
        r.figure(run_figure(pescara, "P_E-x"), "png")
    with pytest.raises(RendererUnavailable, match="PDF reports needs Chromium"):
        r.html_to_pdf("<p>x</p>")


def test_report_numbers_are_the_runs(pescara: RunResult, cli_json: dict) -> None:
    rep = document.build(pescara)
    page = document.to_html(rep)
    blob = re.search(r"<script id='beac-run' type='application/json'>(.*?)</script>", page,
                     re.S)
    assert blob
    embedded = json.loads(blob.group(1).replace("<\\/", "</"))
    # the same run as `beac run pescara --json` in another process: the same numbers
    assert embedded["run"]["metrics"] == cli_json["metrics"]
    assert embedded["run"]["settings"]["pots"] == cli_json["settings"]["pots"]
    m = cli_json["metrics"]
    for key in ("frequency_cpm", "stroke_in", "engine_clearance_in", "bounce_clearance_in"):
        assert f">{document.num(m[key])}<" in page, key
    comp = {c["key"]: c for c in rep.comparison}
    assert comp["frequency_cpm"]["this_run"] == m["frequency_cpm"]
    assert comp["frequency_cpm"]["analog_1959"] == 600 and comp["frequency_cpm"]["pescara"] == 613
    # the digital reference column agrees with the run (issue 3's check, kept in the report)
    assert comp["stroke_in"]["reference"] == pytest.approx(m["stroke_in"], rel=1e-6)
    assert all(figure_has_data(f) for f in rep.figures.values())
    # self-contained and small: the figures drawn as SVG, nothing fetched
    assert len(page.encode()) < document.HTML_LIMIT_BYTES
    assert page.count("<svg") >= len(rep.figures) and "<script src" not in page
    # interactive: plotly.js inlined once, the traces thinned
    live = document.to_html(rep, interactive=True)
    assert len(re.findall(r"plotly\.js v\d+\.\d+\.\d+", live)) == 1
    assert "<script src" not in live


def test_report_pdf_opens_page_by_page(tmp_path: Path, cli_json: dict) -> None:
    out = tmp_path / "report.pdf"
    proc = subprocess.run([sys.executable, "-m", "beac.cli", "report", "pescara", "--out",
                           str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    info = subprocess.run(["pdfinfo", str(out)], capture_output=True, text=True, check=True)
    pages = int(re.search(r"Pages:\s+(\d+)", info.stdout).group(1))
    assert pages >= 4
    subprocess.run(["pdftoppm", "-r", "30", "-png", str(out), str(tmp_path / "page")],
                   check=True, timeout=300)
    pngs = sorted(tmp_path.glob("page-*.png"))
    assert len(pngs) == pages and all(p.stat().st_size > 1000 for p in pngs)
    text = subprocess.run(["pdftotext", "-layout", str(out), "-"], capture_output=True,
                          text=True, check=True).stdout
    m = cli_json["metrics"]
    for key in ("frequency_cpm", "stroke_in", "peak_engine_pressure_psia"):
        assert document.num(m[key]) in text, key
    assert "Fig. 28" in text and "Fig. 29" in text and "Fig. 30" in text
    assert "A_E dropped" in text and "Beside section 16" in text


def test_report_command_refuses_a_bad_output_name(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "beac.cli", "report", "pescara", "--out",
                           str(tmp_path / "r.docx")], capture_output=True, text=True)
    assert proc.returncode == 2 and ".html or .pdf" in proc.stderr


def test_a_run_too_short_to_settle_says_so(pescara: RunResult) -> None:
    """A report of a few cycles names the run's length, not a 'decaying' engine."""
    short = run_patch("pescara", until=20.0)        # 0.2 s of the machine: one cycle
    assert short.metrics()["state"] != "steady"
    page = document.to_html(document.build(short, reference=False), interactive=True)
    assert "Too short to tell" in page
    assert "Too short to tell" not in document._metrics_html(
        document.build(pescara, reference=False).run)
