"""The browser console under load: ``pescara`` at the real machine's pace in
headless Chromium (Debian's /usr/bin/chromium via Playwright), with the patch board
(in the recorder's place) and the machine (in the side drawer) both on the screen.

Counts requestAnimationFrame callbacks (frames drawn per second), the longest
gap between two of them, the page's JS heap at start and end (each read
after a forced garbage collection, so that growth means memory kept), and the
time to apply one update to the board (board_update_ms_p95).

    python bench/console.py [--seconds 60]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import result  # noqa: E402
from beac.api.local import running_server  # noqa: E402

ART = Path(__file__).resolve().parents[1] / "artifacts" / "console"

PROBE = """() => {
  window.__bench = { frames: 0, longest: 0, last: performance.now() };
  const tick = (now) => {
    const b = window.__bench;
    b.frames += 1;
    b.longest = Math.max(b.longest, now - b.last);
    b.last = now;
    requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
}"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    ART.mkdir(parents=True, exist_ok=True)
    with running_server() as (host, _), sync_playwright() as p:
        base = f"http://{host}"
        b = p.chromium.launch(executable_path="/usr/bin/chromium", args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--enable-precise-memory-info", "--js-flags=--expose-gc"])
        page = b.new_page(viewport={"width": 1920, "height": 1080})
        page.goto(f"{base}/?patch=pescara")
        page.wait_for_function("window.beacConsole && window.beacConsole.hello")
        page.click("#tab-board")
        page.wait_for_selector("#board-svg")
        page.click("#tab-machine")
        page.wait_for_selector("#machine-svg")
        page.select_option("#speed", "real")
        page.click("#mode-OPERATE")
        page.wait_for_timeout(3000)          # past the first frames and plot set-up
        page.evaluate(PROBE)
        heap0 = page.evaluate("(gc(), performance.memory.usedJSHeapSize)") / 2**20
        t0 = time.monotonic()
        page.wait_for_timeout(args.seconds * 1000)
        wall = time.monotonic() - t0
        bench = page.evaluate("window.__bench")
        heap1 = page.evaluate("(gc(), performance.memory.usedJSHeapSize)") / 2**20
        t_comp = page.evaluate("window.beacConsole.lastT")
        draws = page.evaluate("window.beacConsole.drawMs || {xy: [], recorder: []}")
        board = page.evaluate("window.beacConsole.boardMs || []")
        page.screenshot(path=str(ART / "bench-pescara-real-1920.png"))
        b.close()
    fps = bench["frames"] / wall

    def p95(xs: list[float]) -> float | None:
        """None when nothing was drawn (the recorder: the board is in its place)."""
        return float(sorted(xs)[int(0.95 * (len(xs) - 1))]) if xs else None

    def ms(x: float | None, digits: int = 1) -> str:
        return f"{x:.{digits}f} ms" if x is not None else "not drawn"
    print(f"frames drawn per second  {fps:.1f}")
    print(f"longest frame            {bench['longest']:.1f} ms")
    print(f"JS heap                  {heap0:.1f} MB -> {heap1:.1f} MB")
    print(f"computer time reached    {t_comp:.1f} s in {wall:.1f} s of wall time")
    print(f"redraw p95               plotter {ms(p95(draws['xy']))}, "
          f"recorder {ms(p95(draws['recorder']))}")
    print(f"board update p95         {ms(p95(board), 2)} ({len(board)} updates kept)")
    result(fps=fps, long_frame_ms=bench["longest"], heap_growth_mb=heap1 - heap0,
           plotter_draw_ms_p95=p95(draws["xy"]), recorder_draw_ms_p95=p95(draws["recorder"]),
           board_update_ms_p95=p95(board),
           heap_start_mb=heap0, heap_end_mb=heap1, seconds=wall)


if __name__ == "__main__":
    main()
