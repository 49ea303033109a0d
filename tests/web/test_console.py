"""The browser console in real Chromium (Playwright, Debian's /usr/bin/chromium),
against a real ``beac serve``.  Screenshots go to artifacts/console/."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlparse

import httpx
import numpy as np
import pytest
from playwright.sync_api import Browser, Page, sync_playwright

from beac.analysis.runs import run_patch

ART = Path(__file__).resolve().parents[2] / "artifacts" / "console"
CHROMIUM = "/usr/bin/chromium"


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    assert Path(CHROMIUM).exists(), "Debian's chromium is needed (apt-get install chromium)"
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--no-first-run"])
        yield b
        b.close()


class Console:
    """A page on the console that records console errors and every request."""

    def __init__(self, browser: Browser, base: str, path: str) -> None:
        self.page: Page = browser.new_page(viewport={"width": 1920, "height": 1080})
        self.errors: list[str] = []
        self.hosts: set[str] = set()
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("request", lambda r: self.hosts.add(urlparse(r.url).hostname or ""))
        self.page.goto(f"http://{base}{path}")
        self.page.wait_for_function("window.beacConsole && window.beacConsole.hello")

    def js(self, expr: str):  # noqa: ANN201
        return self.page.evaluate(expr)

    def run_until(self, t: float, timeout: float = 60_000) -> None:
        self.page.wait_for_function(f"window.beacConsole.lastT >= {t}", timeout=timeout)

    def shot(self, name: str) -> None:
        ART.mkdir(parents=True, exist_ok=True)
        self.page.screenshot(path=str(ART / f"{name}.png"))

    def check_clean(self) -> None:
        assert not self.errors, self.errors
        assert self.hosts <= {"127.0.0.1"}, self.hosts
        self.page.close()


def trace(c: Console, plot: str, i: int) -> tuple[np.ndarray, np.ndarray]:
    x, y = c.js(f"[Array.from(document.getElementById('{plot}').data[{i}].x),"
                f" Array.from(document.getElementById('{plot}').data[{i}].y)]")
    return np.asarray(x, float), np.asarray(y, float)


def test_relay_driver_square_wave_switches_at_the_sine_zeros(browser: Browser,
                                                            live_server: str) -> None:
    c = Console(browser, live_server, "/?patch=fig25_relay_driver")
    assert c.js("window.beacConsole.hello.patch.id") == "fig25_relay_driver"
    c.page.select_option("#speed", "max")
    c.page.click("#mode-OPERATE")
    c.run_until(8.0)
    c.page.click("#mode-HOLD")
    names = c.js("window.beacConsole.recorder")
    t, drv = trace(c, "recorder", names.index("driver"))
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
    c.page.select_option("#speed", "real")      # 100 computer s a second: 600 s in 6 s
    c.page.click("#mode-OPERATE")
    c.run_until(600.0, timeout=60_000)
    c.page.click("#mode-HOLD")
    x, p = trace(c, "xy", 0)            # volts: x at 0.5 in/V, P_E at 60 psi/V
    last = slice(-500, None)            # the last ~8 cycles (samples 0.17 s apart)
    ref = run_patch("pescara", until=600.0).metrics()
    assert np.max(p[last]) * 60 == pytest.approx(ref["peak_engine_pressure_psia"], rel=0.01)
    assert np.min(x[last]) * 0.5 == pytest.approx(ref["engine_clearance_in"], rel=0.01)
    assert np.max(x[last]) * 0.5 == pytest.approx(ref["engine_clearance_in"] + ref["stroke_in"],
                                                  rel=0.01)
    c.shot("pescara_indicator_diagram")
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
    names = c.js("window.beacConsole.recorder")
    t, xi = trace(c, "recorder", names.index("xi"))
    after = t > t_a + 0.5
    peaks = [i for i in np.nonzero(after)[0][1:-1] if xi[i] > xi[i - 1] and xi[i] >= xi[i + 1]
             and xi[i] > 0]
    ratio = xi[peaks[1]] / xi[peaks[0]]
    period = t[peaks[1]] - t[peaks[0]]
    # ξ'' + (v/m) ξ' + ...: successive peaks shrink by exp(−(P1/2)·T_d), P1 = v/m in 1/s
    assert ratio == pytest.approx(np.exp(-setting / 2 * period), rel=0.01)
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
    c.run_until(200.0, timeout=60_000)
    assert "on" in (lamp.get_attribute("class") or "")        # latched
    c.shot("overload_lamp")
    c.page.click("#mode-RESET")
    c.page.wait_for_function("document.querySelector('#t-computer').textContent === '0.000'")
    assert "on" not in (lamp.get_attribute("class") or "")
    c.check_clean()


def test_the_viewer_link_shows_the_same_traces_read_only(browser: Browser,
                                                         live_server: str) -> None:
    ctl = Console(browser, live_server, "/?patch=fig23_friction")
    share = ctl.page.locator("#share").get_attribute("href")
    assert share and "token" not in share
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
    names = ctl.js("window.beacConsole.recorder")
    i = names.index("F_F")
    t1, f1 = trace(ctl, "recorder", i)
    t2, f2 = trace(view, "recorder", i)
    common, a, b = np.intersect1d(np.round(t1, 6), np.round(t2, 6), return_indices=True)
    assert len(common) > 100 and np.array_equal(f1[a], f2[b])
    view.shot("viewer")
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
