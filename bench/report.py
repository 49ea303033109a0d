"""Headless rendering: cold and warm time for one figure per format and a whole report.

Cold is the first call in this process (Chromium starts); warm is the best of
three after it.  The report times include the run of pescara, Appendix V,
the digital reference and the figures; the run alone is timed as a baseline.
Usage: ``python bench/report.py``.
"""

from __future__ import annotations

import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from _common import best_of, result  # noqa: E402
from beac.analysis.runs import run_patch  # noqa: E402
from beac.report import document  # noqa: E402
from beac.report.figures import run_figure  # noqa: E402
from beac.report.render import renderer  # noqa: E402


def main() -> None:
    t_run, res = best_of(lambda: run_patch("pescara"), repeat=3)
    fig = run_figure(res, "P_E-x")
    r = renderer()
    cold: dict[str, float] = {}
    warm: dict[str, float] = {}
    sizes: dict[str, int] = {}
    for fmt in ("png", "svg", "pdf"):
        t0 = time.perf_counter()
        data = r.figure(fig, fmt)
        cold[fmt] = time.perf_counter() - t0
        warm[fmt], data = best_of(lambda f=fmt: r.figure(fig, f))
        sizes[fmt] = len(data)

    def report_html() -> str:
        return document.to_html(document.build(run_patch("pescara")))

    def report_pdf() -> bytes:
        return document.to_pdf(document.build(run_patch("pescara")))

    t0 = time.perf_counter()
    report_pdf()
    pdf_cold = time.perf_counter() - t0
    html_warm, page = best_of(report_html)
    pdf_warm, pdf = best_of(report_pdf)

    for fmt in cold:
        print(f"figure {fmt}: cold {cold[fmt]:.2f} s, warm {warm[fmt]:.3f} s, "
              f"{sizes[fmt] // 1024} KiB")
    print(f"report html warm {html_warm:.2f} s ({len(page) // 1024} KiB); pdf cold "
          f"{pdf_cold:.2f} s, warm {pdf_warm:.2f} s ({len(pdf) // 1024} KiB); the run alone "
          f"{t_run:.2f} s")
    result(figure_warm_s=round(max(warm.values()), 3), figure_cold_s=round(max(cold.values()), 3),
           figure_png_warm_s=round(warm["png"], 3), figure_svg_warm_s=round(warm["svg"], 3),
           figure_pdf_warm_s=round(warm["pdf"], 3), report_html_warm_s=round(html_warm, 2),
           report_pdf_cold_s=round(pdf_cold, 2), report_pdf_warm_s=round(pdf_warm, 2),
           run_s=round(t_run, 3), figure_target_ratio=round(max(warm.values()) / 0.5, 2),
           report_target_ratio=round(pdf_warm / 5.0, 2))


if __name__ == "__main__":
    main()
