"""The browser console in real Chromium (Playwright, Debian's /usr/bin/chromium),
against a real ``beac serve``.  Screenshots go to artifacts/console/."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from urllib.parse import urlparse

import httpx
import numpy as np
import pytest
from playwright.sync_api import Browser, Page

from beac.api.local import running_server

ART = Path(__file__).resolve().parents[2] / "artifacts" / "console"
CHROMIUM = "/usr/bin/chromium"


class Console:
    """A page on the console that records console errors and every request."""

    def __init__(self, browser: Browser, base: str, path: str, size: tuple[int, int] = (1920, 1080),
                 wait: bool = True) -> None:
        self.page: Page = browser.new_page(viewport={"width": size[0], "height": size[1]})
        self.errors: list[str] = []
        self.hosts: set[str] = set()
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        # an uncaught error with its stack, so a failure says where in the console it arose
        self.page.on("pageerror", lambda e: self.errors.append(f"{e}\n{e.stack or ''}"))
        self.page.on("request", lambda r: self.hosts.add(urlparse(r.url).hostname or ""))
        self.page.goto(f"http://{base}{path}")
        if wait:
            self.page.wait_for_function("window.beacConsole && window.beacConsole.hello && "
                                        "window.beacConsole.ws.readyState === 1")

    def js(self, expr: str):  # noqa: ANN201
        return self.page.evaluate(expr)

    def run_until(self, t: float, timeout: float = 60_000) -> None:
        self.page.wait_for_function(f"window.beacConsole.lastT >= {t}", timeout=timeout)

    def run_held(self, t: float, speed: str = "beac") -> None:
        """OPERATE at ``speed`` until computer time ``t``, then HOLD, and let the last
        frames and the state message arrive."""
        self.page.select_option("#speed", speed)
        self.page.click("#mode-OPERATE")
        self.run_until(t)
        self.page.click("#mode-HOLD")
        self.page.wait_for_function("window.beacConsole.mode === 'HOLD'")
        self.page.wait_for_timeout(300)

    def shot(self, name: str) -> None:
        ART.mkdir(parents=True, exist_ok=True)
        self.page.screenshot(path=str(ART / f"{name}.png"))

    def check_clean(self) -> None:
        assert not self.errors, self.errors
        assert self.hosts <= {"127.0.0.1"}, self.hosts
        self.page.close()


def assert_decay_follows_p1(c: Console, t_a: float, setting: float) -> None:
    """Fig. 6 after P1 was set at t_a: ξ'' + (v/m) ξ' + ... = 0, so successive peaks of ξ
    shrink by exp(−(P1/2)·T_d), P1 = v/m in 1/s."""
    t, xi = record(c, "xi")
    after = t > t_a + 0.5
    peaks = [i for i in np.nonzero(after)[0][1:-1] if xi[i] > xi[i - 1] and xi[i] >= xi[i + 1]
             and xi[i] > 0]
    ratio = xi[peaks[1]] / xi[peaks[0]]
    period = t[peaks[1]] - t[peaks[0]]
    assert ratio == pytest.approx(np.exp(-setting / 2 * period), rel=0.01)


def trace(c: Console, plot: str, i: int) -> tuple[np.ndarray, np.ndarray]:
    x, y = c.js(f"[Array.from(document.getElementById('{plot}').data[{i}].x),"
                f" Array.from(document.getElementById('{plot}').data[{i}].y)]")
    return np.asarray(x, float), np.asarray(y, float)


def record(c: Console, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The time recorder's record of a channel in volts of the physical sign (every sample;
    the strip draws at most a few per pixel)."""
    t, v = c.js(f"""(() => {{ const s = window.beacConsole.strip;
        const k = s.names.indexOf('{name}');
        return [s.t, s.v[k]]; }})()""")
    return np.asarray(t, float), np.asarray(v, float)


def test_relay_driver_square_wave_switches_at_the_sine_zeros(browser: Browser,
                                                            live_server: str) -> None:
    c = Console(browser, live_server, "/?patch=fig25_relay_driver")
    assert c.js("window.beacConsole.hello.patch.id") == "fig25_relay_driver"
    c.page.select_option("#speed", "max")
    c.page.click("#mode-OPERATE")
    c.run_until(8.0)
    c.page.click("#mode-HOLD")
    t, drv = record(c, "driver")
    assert set(np.unique(np.round(drv))) <= {-10.0, 10.0}        # the square wave
    dt = np.median(np.diff(t))
    adjacent = np.diff(t) < 1.5 * dt         # a slow page may have lost frames: skip gaps
    flips = t[1:][(np.diff(np.sign(drv)) != 0) & adjacent]
    zeros = 0.25 + 0.5 * np.round((flips - 0.25) / 0.5)
    assert len(flips) >= 8 and np.max(np.abs(flips - zeros)) <= 1.5e-3   # within a sample
    exact = np.array(c.js("window.beacConsole.relayTimes"))
    zeros = 0.25 + 0.5 * np.arange(len(exact))
    first = exact < 10.0      # later the oscillator's own phase error (1e-11 s a cycle) adds up
    assert first.sum() == 20 and np.max(np.abs(exact[first] - zeros[first])) < 1e-9
    assert np.max(np.abs(exact - zeros)) < 1e-11 * exact.max() + 1e-9
    c.shot("relay_driver")
    c.check_clean()


def test_pescara_indicator_diagram_matches_beac_run(browser: Browser, live_server: str) -> None:
    c = Console(browser, live_server, "/?patch=pescara")
    """Physical axes: the plotter reads psia and inches, and the same paper in volts."""
    c.page.select_option("#speed", "real")      # 100 computer s a second: 600 s in 6 s
    c.page.click("#mode-OPERATE")
    c.run_until(600.0, timeout=60_000)
    c.page.click("#mode-HOLD")
    out = subprocess.run([sys.executable, "-m", "beac.cli", "run", "pescara", "--json"],
                         capture_output=True, text=True, check=True, timeout=300)
    ref = json.loads(out.stdout)["metrics"]
    ref = ref.get("free_piston", ref)
    last = slice(-500, None)            # the last ~8 cycles (samples 0.17 s apart)
    layout = c.js("({x: document.getElementById('xy').layout.xaxis.title.text,"
                  " y: document.getElementById('xy').layout.yaxis.title.text})")
    assert layout == {"x": "x, in (1 V = 0.5 in)", "y": "P_E, psia (1 V = 60 psia)"}
    x, p = trace(c, "xy", 0)            # physical: in and psia
    assert np.max(p[last]) == pytest.approx(ref["peak_engine_pressure_psia"], rel=0.01)
    assert np.min(x[last]) == pytest.approx(ref["engine_clearance_in"], rel=0.01)
    assert np.max(x[last]) == pytest.approx(ref["engine_clearance_in"] + ref["stroke_in"],
                                            rel=0.01)
    # units as the thesis writes them, and still read back by the machine
    assert c.page.input_value('#params input[data-name="A_E"]') == "0.979 ft²"
    assert c.page.input_value('#params input[data-name="v"]') == "0.1 lbf·s/ft"
    # the recorder's gridlines are its time/div, ten divisions across
    rec = c.js("(() => { const l = document.getElementById('recorder').layout.xaxis;"
               " return [l.dtick, l.range[1] - l.range[0]]; })()")
    assert rec == [1, pytest.approx(10.0)]
    c.shot("pescara_indicator_diagram")
    c.page.select_option("#xy-units", "volts")
    c.page.wait_for_function("document.getElementById('xy').dataset.units === 'volts'")
    xv, pv = trace(c, "xy", 0)          # volts: x at 0.5 in/V, P_E at 60 psi/V
    assert np.max(pv[last]) * 60 == pytest.approx(ref["peak_engine_pressure_psia"], rel=0.01)
    assert np.allclose(xv * 0.5, x, rtol=1e-6)
    assert c.js("document.getElementById('xy').layout.yaxis.title.text") == \
        "P_E, V (1 V = 60 psia)"
    c.shot("pescara_indicator_diagram_volts")
    c.check_clean()


def test_a_pot_turned_with_the_keyboard_is_acked_and_the_damping_changes(
        browser: Browser, live_server: str) -> None:
    c = Console(browser, live_server, "/?patch=fig06_mass_spring")
    c.page.select_option("#speed", "beac")
    c.page.click("#mode-OPERATE")
    c.run_until(2.0)
    dial = c.page.locator("#pot-P1")
    dial.focus()
    for _ in range(3):
        dial.press("Shift+ArrowRight")      # coarse: +0.01 each, 0.40 -> 0.43
    dial.press("PageUp")                    # +10 % of the range: 0.53
    c.page.wait_for_function("window.beacConsole.acks.some(a => a.of === 'set')")
    acks = c.js("window.beacConsole.acks.filter(a => a.of === 'set')")
    t_a = acks[-1]["applies_from"]
    setting = float(c.page.locator("#pot-P1").input_value())
    assert setting == pytest.approx(0.53, abs=1e-9)
    c.run_until(t_a + 6.0)
    assert_decay_follows_p1(c, t_a, setting)
    assert c.page.locator(".knob .status.acked").count() >= 1
    c.shot("pot_keyboard")
    c.check_clean()


def test_overload_lamp_lights_and_stays_lit_until_reset(browser: Browser,
                                                        live_server: str) -> None:
    """pescara's A14 (ẍ) passes 50 V on the first compression from start-up."""
    c = Console(browser, live_server, "/?patch=pescara")
    c.page.select_option("#speed", "real")
    c.page.click("#mode-OPERATE")
    c.run_until(100.0, timeout=60_000)
    lamp = c.page.locator('.lamp.overload[data-amp="A14"]')
    assert "on" in (lamp.get_attribute("class") or "")
    title = lamp.get_attribute("title") or ""
    assert "overloaded at t = 5.10" in title
    # the control bar names it with its time in words, and the patch file says why
    note = c.page.locator("#overload-note")
    assert note.is_visible()
    assert "A14 overloaded 5.1 s of computer time after RESET (51 ms of the real machine)" \
        in note.inner_text()
    note.locator("summary").click()
    assert "5,000 ft/s² that 50 V stands for on A14" in note.inner_text()
    c.run_until(200.0, timeout=60_000)
    assert "on" in (lamp.get_attribute("class") or "")        # latched
    c.shot("overload_lamp")
    c.page.click("#mode-RESET")
    c.page.wait_for_function("document.querySelector('#t-computer').textContent === '0.000'")
    assert "on" not in (lamp.get_attribute("class") or "")
    assert not note.is_visible()
    c.check_clean()


def test_the_viewer_link_shows_the_same_traces_read_only(browser: Browser,
                                                         live_server: str) -> None:
    ctl = Console(browser, live_server, "/?patch=fig23_friction")
    share = ctl.page.locator("#share").get_attribute("href")
    assert share and "token" not in share and "patch=" not in share
    assert ctl.js("window.beacConsole.session") not in share     # the viewer id, not the id
    view = Console(browser, live_server, urlparse(share).path + "#" + urlparse(share).fragment)
    assert view.js("window.beacConsole.hello.role") == "viewer"
    assert view.page.locator("#pot-P13").is_disabled()
    assert view.page.locator("#mode-OPERATE").is_disabled()
    ctl.page.select_option("#speed", "beac")
    ctl.page.click("#mode-OPERATE")
    ctl.run_until(3.0)
    view.run_until(3.0)
    ctl.page.click("#mode-HOLD")
    t1, f1 = record(ctl, "F_F")
    t2, f2 = record(view, "F_F")
    common, a, b = np.intersect1d(np.round(t1, 6), np.round(t2, 6), return_indices=True)
    assert len(common) > 100 and np.array_equal(f1[a], f2[b])
    view.shot("viewer")
    # the link wraps inside its panel (a session's link is one long word)
    ctl.page.click("#tab-share")
    inside = ctl.js("(() => { const a = document.getElementById('share').getBoundingClientRect();"
                    " const p = document.getElementById('view-share').getBoundingClientRect();"
                    " return [a.right, p.right]; })()")
    assert inside[0] <= inside[1] + 0.5, inside
    # the recorder's negative ticks carry a minus sign, as the plotter's do
    ticks = ctl.js("document.getElementById('recorder').layout.yaxis.ticktext")
    assert any(t.startswith("\u2212") for t in ticks) and not any("-" in t for t in ticks), ticks
    ctl.check_clean()
    view.check_clean()


def test_the_console_reconnects_when_the_server_closes_the_socket(browser: Browser,
                                                                   live_server: str) -> None:
    c = Console(browser, live_server, "/?patch=fig23_friction")
    c.page.select_option("#speed", "beac")
    c.page.click("#mode-OPERATE")
    c.run_until(1.0)
    sid = c.js("window.beacConsole.session")
    token = c.js("window.beacConsole.token")
    r = httpx.post(f"http://{live_server}/api/sessions/{sid}/disconnect",
                   headers={"X-Session-Token": token})
    assert r.status_code == 204
    c.page.wait_for_function("document.querySelector('#conn').textContent.startsWith('reconnect')")
    c.page.wait_for_function("document.querySelector('#conn').textContent === 'connected'",
                             timeout=15_000)
    t_before = c.js("window.beacConsole.lastT")
    c.run_until(t_before + 1.0)                   # the traces go on
    assert c.js("window.beacConsole.hello.role") == "controller"
    c.shot("reconnected")
    c.check_clean()


def test_exports_and_the_report_use_the_servers_renderer(browser: Browser, live_server: str,
                                                         tmp_path: Path) -> None:
    """Save the plotter and the recorder as the server renders them, then the run's report."""
    c = Console(browser, live_server, "/?patch=fig06_mass_spring")
    c.page.select_option("#speed", "max")
    c.page.click("#mode-OPERATE")
    c.run_until(5.0)
    c.page.click("#mode-HOLD")
    ink_x, ink_y = trace(c, "xy", 0)
    for button, magic in (("#save-xy-png", b"\x89PNG"), ("#save-xy-svg", b"<svg"),
                          ("#save-rec-png", b"\x89PNG"), ("#save-rec-svg", b"<svg")):
        with c.page.expect_download() as dl:
            c.page.click(button)
        path = tmp_path / dl.value.suggested_filename
        dl.value.save_as(path)
        data = path.read_bytes()
        assert magic in data[:300], button
        assert len(data) > 5000
    assert dl.value.suggested_filename == "fig06_mass_spring-recorder.svg"
    # the plotter's export is the page's own ink, titled with its channels
    svg = (tmp_path / "fig06_mass_spring-xy.svg").read_text()
    assert "against" in svg and len(ink_x) == len(ink_y) > 100
    c.page.click("#tab-share")
    c.page.click("#report")
    c.page.wait_for_selector("#report-link:not([hidden])", timeout=120_000)
    href = c.page.get_attribute("#report-link", "href")
    r = httpx.get(f"http://{live_server}{href}", timeout=120)
    assert r.status_code == 200 and "Spring" in r.text
    until = float(c.js("window.beacConsole.lastT"))
    job = httpx.get(f"http://{live_server}{href.rsplit('/', 1)[0]}", timeout=30).json()
    assert job["request"]["until_computer_s"] >= until * 0.9      # as long as the session ran
    c.shot("exports-and-report")
    c.check_clean()


BOX_JS = """(sels) => sels.map((s) => { const r = document.querySelector(s).getBoundingClientRect();
  return [s, r.left, r.top, r.right, r.bottom]; })"""


def overlap(a: list[float], b: list[float]) -> bool:
    return a[1] < b[3] - 0.5 and b[1] < a[3] - 0.5 and a[2] < b[4] - 0.5 and b[2] < a[4] - 0.5


@pytest.mark.parametrize("size", [(1366, 768), (1920, 1080)], ids=["laptop", "projector"])
@pytest.mark.parametrize("present", [False, True], ids=["normal", "presentation"])
def test_one_screen_holds_the_plotter_the_recorder_and_the_selected_pot(
        browser: Browser, live_server: str, size: tuple[int, int], present: bool) -> None:
    c = Console(browser, live_server, "/?patch=pescara", size=size)
    if present:
        c.page.click("#present")
        c.page.wait_for_function("document.body.classList.contains('present')")
    c.page.select_option("#speed", "real")
    c.page.click("#mode-OPERATE")
    c.run_until(120.0)
    c.page.wait_for_timeout(500)             # the plots settle into their boxes
    parts = ["#xy", "#recorder", "#knob-dial", "#knob-num", "#mode-RESET", "#speed-dial",
             "header#top", "#bar", "#plotter-panel", "#stage"]
    if not present or size[0] >= 1700:
        parts.append("#drawer")
    boxes = c.page.evaluate(BOX_JS, parts)
    w, h = size
    for b in boxes:
        assert b[1] >= 0 and b[2] >= 0 and b[3] <= w + 0.5 and b[4] <= h + 0.5, b
    big = [b for b in boxes if b[0] in ("header#top", "#bar", "#plotter-panel", "#stage",
                                        "#drawer")]
    for i, a in enumerate(big):
        for b in big[i + 1:]:
            assert not overlap(a, b), (a, b)
    xy, rec = boxes[0], boxes[1]
    assert xy[4] - xy[2] > 0.4 * h and rec[4] - rec[2] > 0.4 * h     # the plots dominate
    # the plot's own svg fits its box: nothing drawn under the next panel
    svg = c.js("document.querySelector('#xy .main-svg').getBoundingClientRect().bottom")
    assert svg <= c.js("document.querySelector('#plotter-panel').getBoundingClientRect().bottom")
    assert c.js("document.scrollingElement.scrollHeight") <= h
    if present:
        assert c.js("document.getElementById('xy').data[0].line.width") >= 4
        assert c.js("document.getElementById('xy').layout.font.size") >= 18
    _axis_titles_fit(c)
    c.shot(f"layout-{w}x{h}-{'presentation' if present else 'normal'}")
    if present and size[0] < 1700:
        # the side panels and the board beside the plotter in large type: the plotter is
        # small, and its axis titles break into two lines, or drop their "(1 V = ...)",
        # rather than run past its edges
        c.page.click("#drawer-toggle")
        c.page.wait_for_timeout(800)
        c.page.click("#tab-board")              # the board beside it, as in a lesson
        c.page.wait_for_timeout(800)
        _axis_titles_fit(c)
        c.shot(f"layout-{w}x{h}-presentation-panels")
    c.check_clean()


TITLES_JS = """() => { const box = document.getElementById('xy').getBoundingClientRect();
  return [...document.querySelectorAll('#xy .xtitle, #xy .ytitle')].map((t) => {
    const r = t.getBoundingClientRect();
    return [t.textContent, r.left - box.left, r.top - box.top, box.right - r.right,
            box.bottom - r.bottom]; }); }"""


def _axis_titles_fit(c: Console) -> None:
    """Both axis titles of the plotter are drawn whole, inside the plotter."""
    titles = c.page.evaluate(TITLES_JS)
    assert len(titles) == 2, titles
    for t in titles:
        assert min(t[1:]) >= -0.5, t


def test_reset_starts_fresh_paper_and_keep_paper_overlays_each_run(
        browser: Browser, live_server: str) -> None:
    c = Console(browser, live_server, "/?patch=fig06_mass_spring")
    c.page.select_option("#speed", "max")
    c.page.click("#mode-OPERATE")
    c.run_until(5.0)
    c.page.click("#mode-RESET")
    c.page.wait_for_function("window.beacConsole.mode === 'RESET' && "
                             "document.getElementById('xy').data[0].x.length === 0")
    c.run_held(1.5)
    t_end = c.js("window.beacConsole.lastT")
    names = c.js("window.beacConsole.recorder")
    t_drawn, _ = trace(c, "recorder", names.index("xi"))
    assert t_drawn[0] < 0.05 and t_drawn[-1] <= t_end + 1e-9
    t, xi = record(c, "xi")
    assert t[0] < 0.05 and t[-1] <= t_end + 1e-9 and np.all(np.diff(t) > 0)   # no line back
    assert t_end < 4.0                       # so nothing is from the 5 s before RESET
    px, py = trace(c, "xy", 0)
    assert c.js("document.getElementById('xy').data.length") == 1     # no overlay
    per_volt = abs(c.js("window.beacConsole.hello.channels.find(c => c.name === 'xi').per_volt"))
    assert len(px) == len(xi) and np.allclose(px, xi * per_volt, rtol=1e-12, atol=0)  # this run
    # a typed setting beyond the pot's end stop is refused with the reason, not clamped
    acks = len(c.js("window.beacConsole.acks"))
    c.page.fill("#knob-num", "1.5")
    c.page.press("#knob-num", "Enter")
    assert "end stop" in c.page.inner_text("#knob-why")
    assert len(c.js("window.beacConsole.acks")) == acks
    assert c.js("window.beacConsole.pots.P1") == pytest.approx(0.4)
    # leaving the box puts the setting in force back and takes the refusal away
    c.page.locator("#knob-num").blur()
    assert c.page.inner_text("#knob-why") == ""
    assert c.page.input_value("#knob-num") == "0.400"
    # keep paper: the next RESET keeps this run in its own colour, labelled with P1
    c.page.fill("#knob-num", "0.8")
    c.page.press("#knob-num", "Enter")
    c.page.wait_for_function(f"window.beacConsole.acks.length > {acks}")
    c.page.check("#keep-paper")
    c.page.click("#mode-RESET")
    c.page.wait_for_function("document.getElementById('xy').data.length === 2")
    c.page.click("#mode-OPERATE")
    c.run_until(1.0)
    c.page.click("#mode-HOLD")
    # each run is labelled with the settings it was drawn at
    kept = c.js("document.getElementById('xy').data[1]")
    assert kept["name"] == "run 2: the patch's settings"
    assert np.array_equal(np.asarray(kept["x"], float), px)
    assert kept["line"]["color"] != c.js("document.getElementById('xy').data[0].line.color")
    assert c.js("document.getElementById('xy').data[0].name") == "run 3: P1 = 0.800 (now)"
    c.shot("reset_keep_paper")
    c.check_clean()


def test_a_viewer_follows_the_controllers_pot_without_reload(browser: Browser,
                                                              live_server: str) -> None:
    ctl = Console(browser, live_server, "/?patch=fig06_mass_spring")
    share = ctl.page.locator("#share").get_attribute("href") or ""
    view = Console(browser, live_server, urlparse(share).path + "#" + urlparse(share).fragment)
    assert view.page.input_value("#pot-P1") == "0.4"
    ctl.page.fill("#knob-num", "0.7")
    ctl.page.press("#knob-num", "Enter")
    ctl.page.wait_for_function("window.beacConsole.acks.some(a => a.of === 'set')")
    # the issue asks for the viewer to show it within a second of the change
    view.page.wait_for_function("document.querySelector('#pot-P1').value === '0.7' && "
                                "document.querySelector('#knob-num').value === '0.700'",
                                timeout=1000)
    ctl.page.select_option("#speed", "max")
    view.page.wait_for_function("document.querySelector('#speed').value === 'max'",
                                timeout=1000)
    view.shot("viewer_follows_pot")
    ctl.check_clean()
    view.check_clean()


def test_a_session_longer_than_the_run_cap_still_gets_its_report(browser: Browser) -> None:
    with running_server({"BEAC_MAX_RUN_COMPUTER_S": "40"}) as (base, _):
        c = Console(browser, base, "/?patch=fig06_mass_spring")
        c.page.select_option("#speed", "max")
        c.page.click("#mode-OPERATE")
        c.run_until(60.0)
        c.page.click("#mode-HOLD")
        c.page.click("#tab-share")
        c.page.click("#report")
        c.page.wait_for_selector("#report-link:not([hidden])", timeout=180_000)
        assert "a run may take 40 s" in c.page.inner_text("#report-note")
        href = c.page.get_attribute("#report-link", "href")
        job = httpx.get(f"http://{base}{href.rsplit('/', 1)[0]}", timeout=30).json()
        assert job["status"] == "done" and job["request"]["until_computer_s"] == 40.0
        r = httpx.get(f"http://{base}{href}", timeout=120)
        assert r.status_code == 200 and "Spring" in r.text
        c.shot("long_session_report")
        c.check_clean()


def test_a_page_that_draws_late_keeps_up_without_piling_up_samples(browser: Browser,
                                                                  live_server: str) -> None:
    """A page that cannot draw for a while (a slow machine, a busy projector laptop) goes on
    receiving frames at max speed.  What arrives meanwhile must neither overflow the call
    stack when it is finally drawn (it did, at ~100,000 samples, on a fast CI machine) nor
    grow without bound: the strip keeps its last 5,000 samples (REC_POINTS, recorder.js),
    and they are the newest.  With the damping pot at 0 the mass–spring of Fig. 6 is
    ξ'' = −(K/m) ξ, ξ(0) = 1 ft, ξ'(0) = 0, so ξ = cos 2πt ft, 20 cos 2πt V at 0.05 ft/V."""
    c = Console(browser, live_server, "/?patch=fig06_mass_spring", wait=False)
    # animation frames, and so every draw, held back while window.holdFrames is set
    c.page.add_init_script("""(() => { const raf = window.requestAnimationFrame.bind(window);
        window.requestAnimationFrame = (f) => raf(function again(t) {
            if (window.holdFrames) setTimeout(() => raf(again), 50); else f(t); }); })()""")
    c.page.reload()
    c.page.wait_for_function("window.beacConsole && window.beacConsole.hello && "
                             "window.beacConsole.ws.readyState === 1")
    c.page.fill("#knob-num", "0")
    c.page.press("#knob-num", "Enter")
    c.page.wait_for_function("window.beacConsole.acks.some(a => a.of === 'set')")
    c.page.select_option("#speed", "max")
    c.js("window.holdFrames = true")
    c.page.click("#mode-OPERATE")
    # (polled by timer: Playwright's default polling waits for animation frames)
    c.page.wait_for_function("window.beacConsole.lastT >= 400", polling=100, timeout=120_000)
    c.page.click("#mode-HOLD")
    c.page.wait_for_function("window.beacConsole.mode === 'HOLD'", polling=100)
    c.js("window.holdFrames = false")
    c.page.wait_for_function("window.beacConsole.strip.t.length > 0 && "
                             "window.beacConsole.strip.newT.length === 0", timeout=30_000)
    t, xi = record(c, "xi")
    t_end = c.js("window.beacConsole.lastT")
    assert 1000 < len(t) <= 5000
    assert t[-1] == pytest.approx(t_end, abs=0.05) and t_end >= 400.0
    assert np.all(np.diff(t) > 0)
    np.testing.assert_allclose(xi, 20.0 * np.cos(2 * np.pi * t), atol=0.02)
    c.check_clean()


def test_a_mistyped_patch_shows_the_list_with_the_closest_name(browser: Browser,
                                                               live_server: str) -> None:
    c = Console(browser, live_server, "/?patch=pescarra", wait=False)
    c.page.wait_for_selector("#chooser:not([hidden])")
    assert c.page.inner_text("#chooser .suggestion a.suggested").startswith("pescara")
    listed = httpx.get(f"http://{live_server}/api/patches").json()
    assert c.page.locator("#chooser li").count() == len(listed)
    assert "pescarra" in c.page.inner_text("#chooser h2")
    # figures named as the thesis names them
    text = c.page.inner_text("#chooser")
    assert "Fig. 9, 10: Isentropic" in text and "Fix 1: function-generator gas spring" in text
    assert "Conclusions" not in text and "Fig. Fix" not in text
    c.shot("unknown_patch")
    c.check_clean()


@pytest.mark.parametrize("path,selector", [("/docs", ".opblock"),
                                           ("/redoc", "[data-section-id^='tag/']")])
def test_the_api_documentation_renders_with_the_network_blocked(
        browser: Browser, live_server: str, path: str, selector: str) -> None:
    page = browser.new_page(viewport={"width": 1366, "height": 768})
    blocked: list[str] = []

    def route(r) -> None:  # noqa: ANN001
        if urlparse(r.request.url).hostname == "127.0.0.1":
            r.continue_()
        else:
            blocked.append(r.request.url)
            r.abort()

    page.route("**/*", route)
    page.goto(f"http://{live_server}{path}")
    page.wait_for_selector(selector, timeout=30_000)
    assert page.locator(selector).count() >= 5
    assert not blocked, blocked
    ART.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ART / f"docs{path.replace('/', '-')}.png"))
    page.close()
