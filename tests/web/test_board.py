"""The patch board in real Chromium against a real ``beac serve``: the drawing is the
patch (one symbol per element, one wire per input connection, nothing on top of
anything), and it is live (volts, overloads, relay contacts, pots).  Screenshots go to
artifacts/console/."""

from __future__ import annotations

import tomllib
from collections import Counter
from urllib.parse import urlparse

import httpx
import numpy as np
import pytest
from playwright.sync_api import Browser
from test_console import ART, Console, assert_decay_follows_p1, overlap, record

from beac.engine.patch import GROUND, PATCH_DIR, load_runnable

SIGNAL_FIELDS = ("from", "x", "y", "divisor", "energized", "released")

# every drawn symbol's box on the screen: elements, the pots on wires, folded sub-circuits
BOXES_JS = """() => [...document.querySelectorAll('#board-svg g.element > rect.hit,'
    + ' #board-svg g.pot[data-wire] > circle, #board-svg g.group.folded > rect')]
  .map((r) => { const b = r.getBoundingClientRect(); const g = r.parentNode;
    return [g.dataset.element || g.dataset.wire || g.dataset.group,
            b.left, b.top, b.right, b.bottom]; })"""


def connections(patch_id: str) -> Counter[tuple[str, str]]:
    """(from, to) of every input connection in the patch file, ground left out (the
    board marks a grounded input on its symbol instead of drawing a wire)."""
    out: Counter[tuple[str, str]] = Counter()
    for e in load_runnable(patch_id).elements.values():
        for inp in e.fields.get("inputs", []):
            if inp.source != GROUND:
                out[(inp.source, e.id)] += 1
        for key in SIGNAL_FIELDS:
            if key in e.fields and e.fields[key] != GROUND:
                out[(e.fields[key], e.id)] += 1
    return out


def on_elements(patch_id: str) -> set[str]:
    """Pots that are elements of their own (type pot) rather than on a summing input."""
    return {e.fields["pot"] for e in load_runnable(patch_id).elements.values() if e.type == "pot"}


def open_board(c: Console, patch_id: str) -> None:
    c.page.click("#tab-board")
    c.page.wait_for_selector(f'#board-svg[data-patch="{patch_id}"]', timeout=30_000)


def unfold(c: Console, patch_id: str) -> None:
    c.page.click("#board-open")
    c.page.wait_for_selector(f'#board-svg[data-patch="{patch_id}"][data-folded=""]',
                             timeout=30_000)


def assert_no_overlaps(boxes: list[list]) -> None:
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert not overlap(a, b), (a, b)


def test_every_patch_draws_one_symbol_per_element_and_one_wire_per_input(
        browser: Browser, live_server: str) -> None:
    ids = [p["id"] for p in httpx.get(f"http://{live_server}/api/patches").json()]
    assert len(ids) >= 16
    c = Console(browser, live_server, "/?patch=fig06_mass_spring")
    open_board(c, "fig06_mass_spring")
    for pid in ids:
        if c.js("window.beacConsole.hello.patch.id") != pid:
            c.page.select_option("#patch", pid)
            c.page.wait_for_function(f"window.beacConsole.hello.patch.id === '{pid}'")
        c.page.wait_for_selector(f'#board-svg[data-patch="{pid}"]', timeout=30_000)
        unfold(c, pid)
        detail = httpx.get(f"http://{live_server}/api/patches/{pid}").json()
        drawn = c.js("[...document.querySelectorAll('#board-svg g.element')]"
                     ".map((g) => g.dataset.element)")
        assert sorted(drawn) == sorted(e["id"] for e in detail["elements"]), pid
        types = c.js("Object.fromEntries([...document.querySelectorAll('#board-svg g.element')]"
                     ".map((g) => [g.dataset.element, g.dataset.type]))")
        assert types == {e["id"]: e["type"] for e in detail["elements"]}, pid
        wires = c.js("[...document.querySelectorAll('#board-svg g.wire')].map((g) => "
                     "[g.dataset.from, g.dataset.to, g.querySelector('path').getAttribute('d')])")
        assert Counter((a, b) for a, b, _ in wires) == connections(pid), pid
        assert all(d.startswith("M") for _, _, d in wires), pid     # every wire is drawn
        # a pot on a wire is a circle of its own, with the setting the machine uses
        pots = c.js("[...document.querySelectorAll('#board-svg g.pot')].map((g) => "
                    "[g.dataset.pot, g.querySelector('.setting').textContent])")
        settings = {p["name"]: p["setting"] for p in detail["pots"]}
        assert {name for name, _ in pots} == set(settings), pid
        for name, text in pots:
            assert text == f"{settings[name]:.3f}", (pid, name)
        # the teaching notes beside the board are the patch file's own [teach] table
        teach = tomllib.loads((PATCH_DIR / f"{pid}.toml").read_text(encoding="utf-8"))["teach"]
        shown = c.page.locator("#board-teach").inner_text()
        for text in [teach["shows"], *teach["try"], teach["watch"]]:
            assert text in shown, (pid, text)
        boxes = c.js(BOXES_JS)
        assert len(boxes) == len(drawn) + sum(1 for p in detail["pots"]
                                              if p["name"] not in on_elements(pid))
        assert_no_overlaps(boxes)
    c.check_clean()


def test_fig06_board_marks_the_gains_and_fig27_folds_its_sub_circuits(
        browser: Browser, live_server: str) -> None:
    c = Console(browser, live_server, "/?patch=fig06_mass_spring")
    open_board(c, "fig06_mass_spring")
    # A3 (ξ) reaches A1 through P2 on a 10× input; A2 (−ξ) reaches A3 on a 1× input
    gain = c.js("""(() => { const w = document.querySelector(
        '#board-svg g.wire[data-from="A3"][data-to="A1"]');
        return [w.dataset.pot, w.dataset.gain, w.querySelector('.gain').textContent]; })()""")
    assert gain == ["P2", "10", "10"]
    assert c.js("document.querySelector('#board-svg g.wire[data-from=\"A2\"][data-to=\"A3\"]"
                " .gain')") is None
    c.shot("board-fig06")
    c.page.select_option("#patch", "pescara")
    c.page.wait_for_selector('#board-svg[data-patch="pescara"]', timeout=30_000)
    folded = c.js("document.querySelector('#board-svg').dataset.folded").split()
    assert folded == ["bounce", "compressor", "engine", "friction"]
    # the Newton loop is drawn element by element, each sub-circuit as one box
    own = {e for e, spec in load_runnable("pescara").elements.items()
           if spec.origin == "pescara.toml"}
    drawn = set(c.js("[...document.querySelectorAll('#board-svg g.element')]"
                     ".map((g) => g.dataset.element)"))
    assert drawn == own
    assert c.js("document.querySelectorAll('#board-svg g.group.folded').length") == 4
    assert_no_overlaps(c.js(BOXES_JS))
    c.page.click('#board-svg g.group[data-group="engine"]')
    c.page.wait_for_selector('#board-svg[data-folded="bounce compressor friction"]')
    assert c.js("document.querySelectorAll('#board-svg g.element').length") == len(own) + 17
    assert_no_overlaps(c.js(BOXES_JS))
    c.shot("board-pescara-engine-open")
    c.check_clean()



WATCH_JS = """([sel, name]) => { window[name] = [];
  const g = document.querySelector(sel);
  new MutationObserver(() => {
    const shown = [...g.querySelectorAll('.blade')]
      .filter((b) => getComputedStyle(b).display !== 'none')
      .map((b) => (b.classList.contains('energized') ? 'energized' : 'released'));
    window[name].push([g.dataset.state ?? null, shown.join(','), g.getAttribute('class'),
                       window.beacConsole.lastT]);
  }).observe(g, { attributes: true, attributeFilter: ['data-state', 'class'] }); }"""


def test_fig25_contact_drawing_follows_the_relay_and_its_volts_read_as_the_meter(
        browser: Browser, live_server: str) -> None:
    c = Console(browser, live_server, "/?patch=fig25_relay_driver")
    open_board(c, "fig25_relay_driver")
    c.page.evaluate(WATCH_JS, ['#board-svg g.element[data-element="LAMP"]', "__contact"])
    c.page.select_option("#speed", "beac")
    c.page.click("#mode-OPERATE")
    c.run_until(3.3)
    c.page.click("#mode-HOLD")
    c.page.wait_for_function("window.beacConsole.mode === 'HOLD'")
    changes = c.js("window.__contact")
    exact = [t for t in c.js("window.beacConsole.relayTimes") if t <= changes[-1][3] + 1.0]
    t, xi = record(c, "xi")
    assert len(exact) >= 6 and len(changes) == len(exact)       # one change per switching
    for k, (state, shown, _, at) in enumerate(changes):
        # RD is energized while ξ > 0 (the patch file): the state after the k-th switching
        after = xi[np.searchsorted(t, exact[k] + 1e-6)]
        assert state == ("energized" if after > 0 else "released"), (k, changes)
        assert shown == state                                    # the blade drawn is that one
        lo = exact[k - 1] if k else -np.inf
        hi = exact[k + 1] if k + 1 < len(exact) else np.inf
        assert lo < at < hi, (k, at, exact)
    # the relay driver's volts on the board read as the meter switched to it
    c.page.click("#tab-lamps")
    c.page.select_option("#meter-amp", "AR")
    c.page.click("#mode-HOLD")            # a control: the server answers with its state
    c.page.wait_for_function("document.querySelector('#meter').textContent !== '—'")
    c.page.wait_for_timeout(300)
    meter = float(c.page.locator("#meter").inner_text())
    board = c.page.locator('#board-svg g.element[data-element="AR"] .volts').text_content()
    assert board.endswith(" V") and abs(meter) == pytest.approx(10.0, abs=1e-3)
    assert float(board[:-2]) == pytest.approx(meter, abs=0.005)
    c.page.click("#tab-board")
    c.shot("board-fig25")
    c.check_clean()


def test_pescara_overloaded_amplifier_is_red_on_the_board_with_its_lamp(
        browser: Browser, live_server: str) -> None:
    """A14 (ẍ) passes 50 V on the first compression from start-up (the lamps' test)."""
    c = Console(browser, live_server, "/?patch=pescara")
    open_board(c, "pescara")
    c.page.evaluate(WATCH_JS, ['#board-svg g.element[data-element="A14"]', "__board"])
    c.page.evaluate(WATCH_JS, ['.lamp.overload[data-amp="A14"]', "__lamp"])
    c.page.select_option("#speed", "real")
    c.page.click("#mode-OPERATE")
    c.run_until(30.0, timeout=60_000)
    board = [x for x in c.js("window.__board") if "over" in x[2].split()]
    lamp = [x for x in c.js("window.__lamp") if "on" in x[2].split()]
    assert board and lamp and board[0][3] == lamp[0][3]       # the same moment
    lit = set(c.js("Object.keys(window.beacConsole.lamps)"))
    drawn = set(c.js("[...document.querySelectorAll('#board-svg g.element')]"
                     ".map((g) => g.dataset.element)"))
    red = set(c.js("[...document.querySelectorAll('#board-svg g.element.over')]"
                   ".map((g) => g.dataset.element)"))
    assert "A14" in red and red == lit & drawn
    c.shot("board-pescara-overload")
    c.page.click("#mode-RESET")
    c.page.wait_for_function("document.querySelector('#t-computer').textContent === '0.000'")
    assert c.js("document.querySelectorAll('#board-svg g.element.over').length") == 0
    c.check_clean()


def test_clicking_p1_on_fig06s_board_selects_it_and_the_keys_turn_it(
        browser: Browser, live_server: str) -> None:
    c = Console(browser, live_server, "/?patch=fig06_mass_spring")
    open_board(c, "fig06_mass_spring")
    c.page.select_option("#knob-name", "P2")
    c.page.select_option("#speed", "beac")
    c.page.click("#mode-OPERATE")
    c.run_until(2.0)
    c.page.click('#board-svg g.pot[data-pot="P1"]')
    assert c.page.input_value("#knob-name") == "P1"
    assert c.js("document.activeElement.id") == "knob-dial"
    assert c.js("document.querySelector('#board-svg g.pot[data-pot=\"P1\"]')"
                ".classList.contains('selected')")
    for _ in range(3):
        c.page.keyboard.press("Shift+ArrowRight")     # coarse: +0.01 each, 0.40 -> 0.43
    c.page.keyboard.press("PageUp")                   # +10 % of the range: 0.53
    c.page.wait_for_function("window.beacConsole.acks.filter(a => a.of === 'set').length >= 4")
    t_a = c.js("window.beacConsole.acks.filter(a => a.of === 'set')")[-1]["applies_from"]
    setting = float(c.page.input_value("#knob-num"))
    assert setting == pytest.approx(0.53, abs=1e-9)
    c.page.wait_for_function("document.querySelector('#board-svg g.pot[data-pot=\"P1\"]"
                             " .setting').textContent === '0.530'")
    c.run_until(t_a + 6.0)
    assert_decay_follows_p1(c, t_a, setting)             # as in the pots' test
    # hover: the element's meaning, its inputs with their gains, its volts and physical value
    c.page.hover('#board-svg g.element[data-element="A3"]')
    tip = c.page.locator("#board-tip").inner_text()
    assert "A3 — summer" in tip and "inputs: A2 gain 1" in tip
    assert "ft (ξ)" in tip
    c.page.hover('#board-svg g.element[data-element="A1"]')
    tip = c.page.locator("#board-tip").inner_text()
    assert "A1 × P1 (0.530) gain 1" in tip and "A3 × P2" in tip and "gain 10" in tip
    c.shot("board-fig06-hover")
    c.check_clean()


def test_a_viewer_sees_the_same_live_board_read_only(browser: Browser,
                                                    live_server: str) -> None:
    """The viewer link's board follows the controller's: a pot the controller turns, and
    the volts of the last sample both pages received; the viewer's click on a pot turns
    nothing (the dial is disabled, no setting is sent)."""
    ctl = Console(browser, live_server, "/?patch=fig06_mass_spring")
    share = urlparse(ctl.page.locator("#share").get_attribute("href"))
    view = Console(browser, live_server, f"{share.path}#{share.fragment}")
    assert view.js("window.beacConsole.hello.role") == "viewer"
    open_board(view, "fig06_mass_spring")
    p1 = '#board-svg g.pot[data-pot="P1"] .setting'
    assert view.page.locator(p1).text_content() == "0.400"
    ctl.page.fill("#knob-num", "0.25")
    ctl.page.press("#knob-num", "Enter")
    view.page.wait_for_function(f"document.querySelector('{p1}').textContent === '0.250'",
                                timeout=5_000)
    ctl.run_held(2.0)
    view.page.wait_for_function("window.beacConsole.mode === 'HOLD'")
    t_c, _ = record(ctl, "xi")
    t_v, _ = record(view, "xi")
    assert t_v[-1] == t_c[-1]                       # both pages got the last frame
    # every amplifier's volts as the controller's board shows them (the held machine's, as
    # its meter reads them), to the board's 0.01 V
    volts = ("Object.fromEntries([...document.querySelectorAll('#board-svg g.element')]"
             ".filter((g) => g.querySelector('.volts'))"
             ".map((g) => [g.dataset.element, g.querySelector('.volts').textContent]))")
    open_board(ctl, "fig06_mass_spring")
    ctl.page.wait_for_timeout(300)
    mine, theirs = ctl.js(volts), view.js(volts)
    assert set(mine) == {"A1", "A2", "A3"} and theirs == mine
    assert all(v.endswith(" V") and v != "0.00 V" for v in mine.values()), mine
    view.page.click('#board-svg g.pot[data-pot="P1"]')
    assert view.page.locator("#knob-dial").is_disabled()
    view.page.keyboard.press("ArrowRight")
    view.page.wait_for_timeout(300)
    assert view.js("window.beacConsole.acks.length") == 0
    assert view.page.locator(p1).text_content() == "0.250"
    view.shot("board-viewer")
    view.check_clean()
    ctl.check_clean()


def test_pescara_machine_tracks_x_and_opens_its_ports_with_the_ic_relay(
        browser: Browser, live_server: str) -> None:
    """The drawn piston stands where x says (within a pixel) at every frame drawn, and the
    ports are drawn open exactly while relay Rp (the IC relay, x > x_p) is energized, as
    the patch's [machine] table declares."""
    c = Console(browser, live_server, "/?patch=pescara")
    c.page.click("#tab-machine")
    c.page.wait_for_selector("#machine-svg")
    spec = tomllib.loads((PATCH_DIR / "pescara.toml").read_text(encoding="utf-8"))["machine"]
    assert spec["ports"] == {"relay": "Rp", "open": "energized", "at": 10.84}
    c.page.select_option("#tdiv", "10")        # the record keeps the last 120 s
    c.page.select_option("#speed", "real")
    c.page.click("#mode-OPERATE")
    c.run_until(300.0, timeout=60_000)
    # a loaded machine draws few frames a stroke: run on until frames have shown the
    # ports both open and closed (so that the check below cannot pass vacuously)
    c.page.wait_for_function("""(() => { const l = window.beacConsole.machineLog || [];
        return l.some((e) => e.port) && l.some((e) => !e.port); })()""", timeout=60_000)
    # the delivery valve is open for a seventh of a stroke: at the BEAC's own pace (a
    # stroke in about 11 s) every frame is a few hundredths of a second of computer time
    c.page.select_option("#speed", "beac")
    c.page.wait_for_function("""(() => { const l = window.beacConsole.machineLog || [];
        return ["intake", "delivery", null].every((v) => l.some((e) => e.valve === v)); })()""",
                             polling=200, timeout=60_000)
    c.page.click("#mode-HOLD")
    c.page.wait_for_function("window.beacConsole.mode === 'HOLD'")
    c.page.wait_for_timeout(300)
    origin = float(c.js("document.querySelector('#machine-svg').dataset.origin"))
    scale = float(c.js("document.querySelector('#machine-svg').dataset.scale"))
    width = c.js("document.querySelector('#machine-svg').getBoundingClientRect().width")
    lo, hi = spec["range"]
    assert scale == pytest.approx((width / 2 - 26 - 40) / (hi - lo))   # 22 in fill the half
    per_volt = next(ch["per_volt"] for ch in c.js("window.beacConsole.hello.channels")
                    if ch["name"] == "x")
    t, xv = record(c, "x")
    x = xv * abs(per_volt)                          # inches
    log = [e for e in c.js("window.beacConsole.machineLog") if t[0] <= e["t"] <= t[-1]]
    assert len(log) > 20
    expected = origin + scale * np.interp([e["t"] for e in log], t, x)
    assert np.max(np.abs(np.array([e["px"] for e in log]) - expected)) <= 1.0
    # the DOM agrees with the last frame: the piston's face where x puts it
    face = c.js("""(() => {
        const s = document.querySelector('#machine-svg').getBoundingClientRect();
        const p = document.querySelector('#machine-svg .piston rect').getBoundingClientRect();
        return p.left + 6 - s.left; })()""")
    assert face == pytest.approx(log[-1]["px"], abs=1.0)
    events = [e for e in c.js("window.beacConsole.relayEvents") if e["element"] == "Rp"]
    assert len(events) >= 10

    def rp_energized(at: float) -> bool:
        before = [e["on"] for e in events if e["t"] <= at]
        return before[-1] if before else not events[0]["on"]
    ports = [(e["port"], rp_energized(e["t"])) for e in c.js("window.beacConsole.machineLog")]
    assert all(p == want for p, want in ports)
    assert {p for p, _ in ports} == {True, False}          # seen open and closed
    # the compressor's valves (eq. 9.2: P_i <= P_c <= P_d, held by A7's two limiters): the
    # intake drawn open while P_C sits at P_i = 14.0 psi, the delivery while at P_d
    assert spec["valves"] == {"element": "A7", "intake": "limit_hi", "delivery": "limit_lo"}
    limits = [e for e in c.js("window.beacConsole.limitEvents") if e["element"] == "A7"]
    assert {e["kind"] for e in limits} == {"limit_hi", "limit_lo", "limit_release"}
    tp, pv = record(c, "P_C")
    p_per_volt = next(ch["per_volt"] for ch in c.js("window.beacConsole.hello.channels")
                      if ch["name"] == "P_C")
    frames = [e for e in c.js("window.beacConsole.machineLog") if tp[0] <= e["t"] <= tp[-1]]
    seen = set()
    def held(at: float) -> str | None:
        before = [q["kind"] for q in limits if q["t"] <= at]
        return before[-1] if before and before[-1] != "limit_release" else None
    for e in frames:
        want = {"limit_hi": "intake", "limit_lo": "delivery"}.get(held(e["t"]))
        assert e["valve"] == want, e
        seen.add(e["valve"])
    assert {"intake", "delivery", None} <= seen            # each drawn at least once
    # and the limiter's engagements are the pressures' (the recorder's own samples, not
    # interpolated across an engagement)
    at = {"limit_hi": [], "limit_lo": []}
    for ts, v in zip(tp, pv, strict=True):
        if (h := held(float(ts))) is not None:
            at[h].append(float(v) * abs(p_per_volt))
    assert at["limit_hi"] and at["limit_lo"]
    assert np.allclose(at["limit_hi"], 14.0, atol=0.05)
    assert np.allclose(at["limit_lo"], 67.9, atol=0.05)
    c.shot("machine-pescara")
    c.check_clean()


def test_fig06_machine_draws_the_mass_at_xi(browser: Browser, live_server: str) -> None:
    c = Console(browser, live_server, "/?patch=fig06_mass_spring")
    c.page.click("#tab-machine")
    c.page.wait_for_selector("#machine-svg")
    c.run_held(1.6)
    origin = float(c.js("document.querySelector('#machine-svg').dataset.origin"))
    scale = float(c.js("document.querySelector('#machine-svg').dataset.scale"))
    t, xv = record(c, "xi")
    x = xv * 0.05                                   # α_ξ = 0.05 ft/V
    last = c.js("window.beacConsole.machineLog.at(-1)")
    assert last["t"] == pytest.approx(t[-1], abs=1e-9)     # in HOLD: the last sample
    assert last["px"] == pytest.approx(origin + scale * x[-1], abs=1.0)
    c.shot("machine-fig06")
    c.check_clean()


INSIDE_JS = """([inner, outer]) => {
  const a = document.querySelector(inner).getBoundingClientRect();
  const b = document.querySelector(outer).getBoundingClientRect();
  return [a.left >= b.left - 0.5, a.top >= b.top - 0.5, a.right <= b.right + 0.5,
          a.bottom <= b.bottom + 0.5, a.width > 200, a.height > 150]; }"""


@pytest.mark.parametrize("size", [(1366, 768), (1920, 1080)], ids=["laptop", "projector"])
@pytest.mark.parametrize("patch", ["fig22_gas_spring_drift", "pescara"])
def test_the_board_and_the_machine_fit_their_panels_side_by_side(
        browser: Browser, live_server: str, size: tuple[int, int], patch: str) -> None:
    c = Console(browser, live_server, f"/?patch={patch}", size=size)
    open_board(c, patch)
    c.page.click("#tab-machine")
    c.page.wait_for_selector("#machine-svg")
    c.page.select_option("#speed", "real" if patch == "pescara" else "beac")
    c.page.click("#mode-OPERATE")
    c.run_until(60.0 if patch == "pescara" else 4.0, timeout=60_000)
    c.page.wait_for_timeout(300)
    assert all(c.page.evaluate(INSIDE_JS, ["#board-svg", "#stage"]))
    assert all(c.page.evaluate(INSIDE_JS, ["#machine-svg", "#drawer"]))
    assert c.js("document.scrollingElement.scrollHeight") <= size[1]
    # both move: the board's numbers and the machine's frames
    assert c.js("window.beacConsole.machineLog.length") > 5
    assert c.js("[...document.querySelectorAll('#board-svg .volts')]"
                ".some((v) => v.textContent.endsWith(' V') && v.textContent !== '0.00 V')")
    c.shot(f"board-machine-{patch}-{size[0]}x{size[1]}")
    c.check_clean()


def test_the_board_figure_page_draws_the_consoles_board_from_the_server(
        browser: Browser, live_server: str) -> None:
    """web/board-figure.html (what a report's board figure is drawn with) served by
    ``beac serve``: the patch's board as the console first folds it, then each folded
    sub-circuit open; every element of the patch drawn, once in each figure."""
    c = Console(browser, live_server, "/board-figure.html?patch=pescara", wait=False)
    c.page.wait_for_selector("body[data-state='done']", timeout=30_000)
    figs = c.js("JSON.parse(document.getElementById('out').textContent).figures")
    board = httpx.get(f"http://{live_server}/api/board/pescara").json()
    assert len(figs) == 1 + len([g for g in board["groups"] if not g["parent"]])
    drawn: set[str] = set()
    for i in range(len(figs)):
        ids = c.js(f"[...document.querySelectorAll('#board-fig-{i} g.element')]"
                   ".map((g) => g.dataset.element)")
        assert len(ids) == len(set(ids))
        drawn |= set(ids)
    detail = httpx.get(f"http://{live_server}/api/patches/pescara").json()
    assert drawn == {e["id"] for e in detail["elements"]}
    c.page.set_viewport_size({"width": 1500, "height": 600})
    c.page.locator("#board-fig-0").screenshot(path=str(ART / "board-figure-pescara.png"))
    c.check_clean()
