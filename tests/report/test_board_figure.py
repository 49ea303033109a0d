"""The patch board as a report's figure: the console's drawing (web/js/board-draw.js,
laid out by elkjs) run by headless Chromium, with the run's values on it.

Each figure is read back from the report as XML: one symbol per element of the compiled
patch (against the API's patch detail), the pots' settings of the run as text, the
amplifiers whose lamps lit drawn red.  The figures go to artifacts/board-figure/ (SVG,
and a PNG of each as Chromium shows it) to be looked at.
"""

from __future__ import annotations

import re
import subprocess
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import pytest

from beac.analysis.runs import RunResult, run_patch
from beac.report import board as boardfig
from beac.report import document
from beac.report.render import find_chromium

SVG = "{http://www.w3.org/2000/svg}"
ET.register_namespace("", SVG[1:-1])
ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts" / "board-figure"


def board_svgs(page: str) -> list[ET.Element]:
    """The board figures of a report page, parsed."""
    return [ET.fromstring(m) for m in re.findall(r'<svg id="board-fig-\d+".*?</svg>', page, re.S)]


def elements(svg: ET.Element) -> list[ET.Element]:
    return [g for g in svg.iter(f"{SVG}g") if "element" in g.get("class", "").split()]


def text_of(g: ET.Element, cls: str) -> list[str]:
    return [t.text or "" for t in g.iter(f"{SVG}text") if cls in t.get("class", "").split()]


def save(name: str, svgs: list[ET.Element], page: str) -> None:
    """SVGs as the report holds them, and each as a PNG (Chromium's screenshot)."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    (ARTIFACTS / f"{name}-report.html").write_text(page, encoding="utf-8")
    chromium = find_chromium()
    for i, svg in enumerate(svgs):
        path = ARTIFACTS / f"{name}-board-{i}.svg"
        path.write_text(ET.tostring(svg, encoding="unicode"), encoding="utf-8")
        w, h = int(svg.get("width")), int(svg.get("height"))
        if chromium:
            subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu",
                            "--hide-scrollbars", f"--window-size={w + 16},{h + 16}",
                            f"--screenshot={path.with_suffix('.png')}", path.as_uri()],
                           capture_output=True, timeout=60, check=False)


def check_board(run: RunResult, rep: document.Report, page: str) -> list[ET.Element]:
    """What every run's board figures show: each element of the compiled patch drawn, at
    most once per figure; the pots' settings and the amplifiers' final volts as text."""
    data = run.to_json()
    svgs = board_svgs(page)
    assert svgs, "no patch board figure in the report"
    want = set(run.machine.patch.elements)       # the elements the console lists
    drawn: set[str] = set()
    for svg in svgs:
        ids = Counter(g.get("data-element") for g in elements(svg))
        assert max(ids.values()) == 1, ids              # one symbol per element
        drawn |= set(ids)
        assert set(ids) <= want
        for g in elements(svg):
            eid = g.get("data-element")
            if g.get("data-type") in ("summer", "integrator", "highgain", "multiplier",
                                      "divider", "funcgen"):
                assert text_of(g, "volts") == [f"{data['final']['volts'][eid]:.2f} V"], eid
    assert drawn == want                                # every element, in some figure
    pots = data["settings"]["pots"]
    shown: dict[str, set[str]] = {}
    for svg in svgs:
        for g in svg.iter(f"{SVG}g"):
            if "pot" in g.get("class", "").split():
                shown.setdefault(g.get("data-pot"), set()).update(text_of(g, "setting"))
    # every pot the patch wires in: on a summing input, or an element of its own
    wired = {w["pot"] for w in rep.board["wires"] if w["pot"]} | {
        e["pot"] for e in rep.board["elements"] if e["type"] == "pot"}
    assert wired and set(shown) == wired
    for name in wired:
        assert shown[name] == {f"{pots[name]:.3f}"}, name
    return svgs


@pytest.fixture(scope="module")
def fig06() -> RunResult:
    return run_patch("fig06_mass_spring", {"P1": 0.25})


def test_fig06_report_draws_its_board_with_the_runs_settings(fig06: RunResult,
                                                             tmp_path: Path) -> None:
    rep = document.build(fig06, reference=False)
    page = document.to_html(rep)
    svgs = check_board(fig06, rep, page)
    assert len(svgs) == 1                               # nothing folded: one figure
    p1 = [g for g in svgs[0].iter(f"{SVG}g")
          if g.get("data-pot") == "P1" and "pot" in g.get("class").split()]
    assert p1 and text_of(p1[0], "setting") == ["0.250"]    # the run's, not the patch's
    # the figure is the board's drawing: its wires carry the gains the patch gives
    gains = sorted(g.get("data-gain") for g in svgs[0].iter(f"{SVG}g")
                   if g.get("class") == "wire" and g.get("data-gain") not in ("", "1"))
    assert gains == ["10", "10"]
    save("fig06_mass_spring", svgs, page)
    # and in the PDF, as text (vector), on a page of its own
    pdf = tmp_path / "fig06.pdf"
    pdf.write_bytes(document.to_pdf(rep))
    text = subprocess.run(["pdftotext", "-layout", str(pdf), "-"], capture_output=True,
                          text=True, check=True).stdout
    board = text[text.index("Patch board"):]
    assert "0.250" in board and "A1" in board and "P3" in board


@pytest.fixture(scope="module")
def pescara() -> RunResult:
    return run_patch("pescara")


def test_pescara_report_board_marks_the_overloaded_amplifier(pescara: RunResult) -> None:
    """A14 (ẍ) passes 50 V on the first compression from start-up: its lamp lights and
    stays lit, so the report's board draws it red; no other amplifier is."""
    data = pescara.to_json()
    assert "A14" in data["lamps"]
    rep = document.build(pescara, reference=False)
    page = document.to_html(rep)
    svgs = check_board(pescara, rep, page)
    # folded as the console first shows it, then each sub-circuit open in a figure
    top = [g for g in rep.board["groups"] if not g["parent"]]
    assert len(top) == 4 and len(svgs) == 1 + len(top)
    red = set()
    for svg in svgs:
        for g in elements(svg):
            if "over" in g.get("class", "").split():
                red.add(g.get("data-element"))
            if g.get("data-type") in ("switch", "relay"):
                relay = g.get("data-element") if g.get("data-type") == "relay" else next(
                    c["from"] for c in rep.board["controls"]
                    if c["kind"] == "contact" and c["to"] == g.get("data-element"))
                want = "energized" if data["final"]["relays"][relay] else "released"
                assert g.get("data-state") == want
                if g.get("data-type") == "switch":     # one blade drawn, the one in use
                    blades = [ln for ln in g.iter(f"{SVG}line") if "blade" in ln.get("class")]
                    assert [b.get("class") for b in blades] == [f"blade {want}"]
    assert red == set(data["lamps"]) == {"A14"}
    assert "A14 (lamp lit at t = " in page
    # too wide for a page at a legible size: the PDF prints it in parts (the same SVG,
    # each part its own viewBox), the page on screen scrolls it whole
    widest = max(svgs, key=lambda s: int(s.get("width")))
    fid = widest.get("id")
    assert int(widest.get("width")) * document.PRINT_SCALE > document.PRINT_PX[0]
    assert f'id="{fid}-part1"' in page and f'id="{fid}-part2"' in page
    assert 'id="board-fig-0-part1"' not in page          # the first fits whole
    save("pescara", svgs, page)


def test_without_chromium_or_elkjs_the_report_says_what_is_missing(
        fig06: RunResult, monkeypatch: pytest.MonkeyPatch) -> None:
    rep = document.build(fig06, reference=False)
    monkeypatch.setattr(boardfig, "ELK_JS", Path("/nonexistent/elk.bundled.js"))
    page = document._board_html(rep)
    assert "not drawn here" in page and "elkjs" in page and "npm ci" in page
    assert "<svg" not in page
    monkeypatch.undo()
    monkeypatch.setenv("BEAC_CHROMIUM", "/nonexistent/chromium")
    rep = document.build(fig06, reference=False)
    page = document.to_html(rep)                 # no Chromium: interactive figures, no board
    assert "The patch board is not drawn here" in page and "BEAC_CHROMIUM" in page
    assert "board-fig-" not in page
