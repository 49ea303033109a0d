"""Headless rendering: plotly figures to PNG/SVG/PDF, report HTML to PDF.

Figures go through kaleido 1.x, which drives a Chromium over the DevTools
protocol.  One kaleido browser is started on first use and kept: the first
figure costs a browser start (about 2 s), later ones a few hundred ms.
MathJax is off and plotly.js comes from the plotly package, so nothing is
fetched from the network.  Kaleido's own synchronous server runs one task at
a time and pairs requests with replies by order, so calls here are
serialised by a lock.

A whole report is printed to PDF by the same Chromium binary, headless, from
an HTML file in a private temporary directory.

Chromium is found from ``BEAC_CHROMIUM`` (a path), else ``chromium`` /
``chromium-browser`` on PATH.  Without it every call raises
:class:`RendererUnavailable` with what to install.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path
from typing import Any

from ..engine.errors import BeacError

FORMATS = ("png", "svg", "pdf")
MEDIA_TYPES = {"png": "image/png", "svg": "image/svg+xml", "pdf": "application/pdf",
               "html": "text/html; charset=utf-8"}
PDF_TIMEOUT_S = 120.0


class RendererUnavailable(BeacError):
    """Headless export needs a Chromium that is not there (or would not start)."""


def find_chromium() -> str | None:
    """The Chromium to use: ``BEAC_CHROMIUM``, else one on PATH."""
    env = os.environ.get("BEAC_CHROMIUM")
    if env:
        return env if Path(env).is_file() and os.access(env, os.X_OK) else None
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    return None


def _missing(what: str) -> RendererUnavailable:
    env = os.environ.get("BEAC_CHROMIUM")
    where = f"BEAC_CHROMIUM={env} is not an executable" if env else "no chromium on PATH"
    return RendererUnavailable(
        f"{what} needs Chromium ({where}): install Debian's chromium "
        "(apt-get install chromium) or set BEAC_CHROMIUM to a Chromium binary",
        field="chromium")


def _plotly_js() -> str:
    import plotly

    return str(Path(plotly.__file__).parent / "package_data" / "plotly.min.js")


class Renderer:
    """Renders figures and report pages with one long-lived headless Chromium."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._started_with: str | None = None

    def _start(self) -> None:
        import kaleido

        path = find_chromium()
        if path is None:
            raise _missing("figure export")
        if self._started_with == path:
            return
        if self._started_with is not None:
            kaleido.stop_sync_server(silence_warnings=True)
        kaleido.start_sync_server(path=path, mathjax=False, plotlyjs=_plotly_js(),
                                  silence_warnings=True)
        self._started_with = path

    def figure(self, fig: Any, fmt: str, *, width: int | None = None,
               height: int | None = None, scale: float = 1.0) -> bytes:
        """The figure as PNG, SVG or PDF bytes."""
        if fmt not in FORMATS:
            raise BeacError(f"unknown figure format {fmt!r}: use one of {', '.join(FORMATS)}",
                            field="format")
        import kaleido

        layout = fig.layout
        opts = {"format": fmt, "width": width or layout.width or 900,
                "height": height or layout.height or 650, "scale": scale}
        with self._lock:
            self._start()
            try:
                out = kaleido.calc_fig_sync(fig, opts=opts)
            except Exception as exc:
                self.close_locked()
                if find_chromium() is None:
                    raise _missing("figure export") from exc
                raise RendererUnavailable(f"Chromium failed to render the figure: {exc}",
                                          field="chromium") from exc
        return bytes(out)

    def html_to_pdf(self, html: str, *, timeout: float = PDF_TIMEOUT_S) -> bytes:
        """Print an HTML page (self-contained: no network) to PDF with headless Chromium."""
        path = find_chromium()
        if path is None:
            raise _missing("PDF reports")
        with tempfile.TemporaryDirectory(prefix="beac-pdf-") as tmp:
            src = Path(tmp) / "report.html"
            out = Path(tmp) / "report.pdf"
            src.write_text(html, encoding="utf-8")
            cmd = [path, "--headless", "--no-sandbox", "--disable-gpu",
                   "--disable-background-networking", "--disable-extensions",
                   "--no-first-run", "--no-pdf-header-footer", f"--user-data-dir={tmp}/profile",
                   f"--print-to-pdf={out}", src.as_uri()]
            try:
                proc = subprocess.run(cmd, capture_output=True, timeout=timeout, check=False)
            except subprocess.TimeoutExpired as exc:
                raise RendererUnavailable(f"Chromium took more than {timeout:g} s to print the "
                                          "report", field="chromium") from exc
            if proc.returncode != 0 or not out.exists():
                tail = proc.stderr.decode(errors="replace").strip().splitlines()[-3:]
                raise RendererUnavailable("Chromium could not print the report: "
                                          + " | ".join(tail), field="chromium")
            return out.read_bytes()

    def close_locked(self) -> None:
        if self._started_with is not None:
            import kaleido

            kaleido.stop_sync_server(silence_warnings=True)
            self._started_with = None

    def close(self) -> None:
        with self._lock:
            self.close_locked()


_DEFAULT: Renderer | None = None
_DEFAULT_LOCK = threading.Lock()


def renderer() -> Renderer:
    """The process's shared renderer (one Chromium for every figure)."""
    global _DEFAULT
    with _DEFAULT_LOCK:
        if _DEFAULT is None:
            _DEFAULT = Renderer()
        return _DEFAULT
