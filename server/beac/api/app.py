"""The FastAPI application: its settings, its guards, its routers, its error shapes.

Errors the engine raises on purpose (:class:`~beac.engine.errors.BeacError`)
become 422 responses naming the field; an unknown patch, session or job is
404.  Nothing from a request is evaluated as code or used as a file path: a
patch is named by its id and looked up among the files of ``patches/``.
Every response is JSON in ASCII, so a lone surrogate a client sent comes
back escaped instead of breaking the response.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import os
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from .. import __version__
from ..engine.errors import BeacError
from ..jobs.service import JobService
from ..jobs.spec import Limits
from .guards import Buckets, EdgeGuard, HostPolicy
from .routes import board, health, patches, render, runs, scale, sessions, sweeps
from .sessions import SessionStore
from .settings import ServerSettings
from .stream import WS_EXPIRED, Doorman

log = logging.getLogger("beac.api")
EXPIRY_TICK_S = 5.0


class AsciiJSON(JSONResponse):
    """JSON with every non-ASCII character escaped: any text a client sent (a lone
    surrogate included) can be echoed in an error without failing to encode."""

    def render(self, content: Any) -> bytes:
        return json.dumps(content, ensure_ascii=True, allow_nan=False,
                          separators=(",", ":")).encode("ascii")


def _short(value: Any, limit: int = 80) -> Any:
    """A value as it may be echoed: scalars and short strings as they are (NaN and the
    infinities, which JSON cannot hold, as their names), anything else as the start of
    its repr and its length."""
    if isinstance(value, float) and not math.isfinite(value):
        return "NaN" if math.isnan(value) else ("Infinity" if value > 0 else "-Infinity")
    if value is None or isinstance(value, bool | float):
        return value
    if isinstance(value, int):
        text = str(value) if value.bit_length() < 200 else "a number of over 60 digits"
        return value if len(text) <= 20 else text[:20] + "..."
    text = value if isinstance(value, str) else repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def _invalid_json(e: dict[str, Any]) -> dict[str, Any]:
    """A body that is not JSON: where the parser stopped and why (FastAPI's own error
    gives the offset in ``loc`` and an empty object as the input)."""
    loc = list(e.get("loc", ()))
    at = loc[1] if len(loc) > 1 and isinstance(loc[1], int) else None
    why = (e.get("ctx") or {}).get("error") or "not JSON"
    where = f" at character {at}" if at is not None else ""
    return {"loc": ["body"], "msg": f"the body is not valid JSON ({why}{where}): send one "
            "JSON object", "type": "json_invalid"}


FASTAPI_UNPARSED = "There was an error parsing the body"
"""FastAPI's 400 for a body its JSON parser failed on without a syntax error."""


def _unreadable_json(cause: BaseException | None) -> dict[str, Any]:
    """A body the JSON parser gave up on: nested past Python's limit, a number of more
    digits than Python converts, text that is not UTF-8."""
    if isinstance(cause, RecursionError):
        why = "nested too deeply"
    elif isinstance(cause, UnicodeError):
        why = "not UTF-8 text"
    elif isinstance(cause, ValueError) and "digits" in str(cause):
        why = "a number with too many digits"
    else:
        why = "unreadable"
    return {"loc": ["body"], "msg": f"the body could not be read as JSON ({why}): send one "
            "JSON object", "type": "json_invalid"}


def _sent_as_bytes(e: dict[str, Any]) -> bool:
    """Whether the error is of a body FastAPI did not parse (not sent as JSON)."""
    return tuple(e.get("loc", ())) == ("body",) and isinstance(e.get("input"), bytes)


def _not_json() -> dict[str, Any]:
    return {"loc": ["body"], "msg": "the body must be a JSON object, sent with the header "
            "Content-Type: application/json", "type": "json_required"}


def _error(status: int, detail: Any, headers: dict[str, str] | None = None) -> AsciiJSON:
    return AsciiJSON({"detail": detail}, status_code=status, headers=headers)


def _install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(BeacError)
    async def beac_error(_: Request, exc: BeacError) -> JSONResponse:
        loc = ["body"] + [x for x in (exc.element, exc.field) if x]
        return _error(422, [{"loc": loc, "msg": exc.message, "type": type(exc).__name__,
                             "source": exc.source}])

    @app.exception_handler(RequestValidationError)
    async def invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        # pydantic echoes the offending input: shortened, so a huge value is not sent back
        out = [_invalid_json(e) if e.get("type") == "json_invalid" else
               _not_json() if _sent_as_bytes(e) else
               {"loc": list(e.get("loc", ())), "msg": e.get("msg", ""),
                "type": e.get("type", ""), "input": _short(e.get("input"))}
               for e in exc.errors()[:20]]
        return _error(422, out)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        if exc.status_code == 400 and exc.detail == FASTAPI_UNPARSED:
            # the JSON parser raised something other than a syntax error
            return _error(422, [_unreadable_json(exc.__cause__)])
        return _error(exc.status_code, exc.detail, getattr(exc, "headers", None))

    @app.exception_handler(OverflowError)
    @app.exception_handler(RecursionError)
    async def too_big(_: Request, exc: Exception) -> JSONResponse:
        # the engine refuses these itself; this is the net under it
        log.warning("a request raised %s: %s", type(exc).__name__, exc)
        what = "too large" if isinstance(exc, OverflowError) else "nested too deeply"
        return _error(422, [{"loc": ["body"], "msg": f"a value in the request is {what} to "
                             "use", "type": type(exc).__name__}])


async def _expire(store: SessionStore) -> None:
    """Every few seconds, close the sessions whose controller has gone."""
    while True:
        await asyncio.sleep(min(EXPIRY_TICK_S, store.idle_s / 4))
        for s in store.expired():
            if s.live is not None:
                with contextlib.suppress(Exception):
                    await s.live.stop(code=WS_EXPIRED, reason="the session expired: its "
                                      "controller has been away too long")


def create_app(settings: ServerSettings | None = None) -> FastAPI:
    cfg = settings or ServerSettings()
    jobs = JobService(cfg.store_dir, Limits(cfg.max_sweep_points, cfg.max_run_computer_s,
                                            cfg.max_run_samples, cfg.max_point_wall_s),
                      max_active=cfg.max_active_jobs, workers=cfg.workers,
                      dask=cfg.dask_address, render_workers=cfg.render_workers,
                      render_timeout_s=cfg.render_timeout_s,
                      max_queued_renders=cfg.max_queued_renders,
                      max_render_points=cfg.max_render_points,
                      max_store_bytes=cfg.max_store_bytes)
    store = SessionStore(cfg.max_sessions, cfg.session_idle_s, cfg.max_sessions_per_address)

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        if not cfg.loopback and not (cfg.api_key or cfg.api_keys):
            log.warning("the job endpoints (/api/runs, /api/sweeps) are off: the server binds "
                        "%s beyond loopback and neither BEAC_API_KEY nor BEAC_API_KEYS is set",
                        cfg.host)
        jobs.resume()          # carry on with what a previous process left unfinished
        expiry = asyncio.get_running_loop().create_task(_expire(store))
        _warm_renderer()
        _warm_engine(app.state.engine_warm)
        yield
        expiry.cancel()
        for s in store:
            if s.live is not None:
                with contextlib.suppress(Exception):
                    await s.live.stop(code=1001, reason="the server is stopping")
        jobs.close()
        _stop_renderer()

    app = FastAPI(title="BEAC console", version=__version__, lifespan=lifespan,
                  default_response_class=AsciiJSON, docs_url=None, redoc_url=None,
                  description="A virtual Boeing Electronic Analog Computer running the "
                              "circuits of Plow (1959).")
    app.state.jobs = jobs
    app.state.settings = cfg
    app.state.sessions = store
    app.state.engine_warm = threading.Event()     # set once the engine's warm-up is over
    app.state.doorman = Doorman(cfg)
    app.state.session_rate = Buckets(cfg.sessions_per_minute / 60.0, cfg.sessions_per_minute)
    _install_error_handlers(app)
    for module in (health, patches, board, sessions, runs, sweeps, render, scale):
        app.include_router(module.router)
    _install_docs(app)
    _install_features(app)
    _install_static(app)
    app.add_middleware(EdgeGuard, policy=HostPolicy(cfg.allowed_hosts, cfg.allowed_origins,
                                                    cfg.host),
                       max_body_bytes=cfg.max_body_bytes)
    return app


def _warm_engine(done: threading.Event) -> None:
    """Load the interpreter's compiled kernel (numba's cache: about 0.4 s, most of it
    holding the interpreter lock) and compile pescara in the background as the server
    starts, so that the first session a class opens does not stall the event loop for
    it (a fresh checkout's first start compiles the kernel here instead, once).  ``done``
    is set when the warm-up is over, however it ended: ``/healthz`` says so (``engine``).

    While the kernel loads, the event loop waits for the lock now and then: /healthz
    answered in 0.14 to 0.23 s just after a start, on an idle machine of two cores."""

    def warm() -> None:
        from ..engine.machine import Machine
        from ..jobs.points import compiled

        try:
            Machine("fig06_mass_spring").run_for(0.01)
            compiled("pescara", None)
        except Exception as exc:     # the first session reports it properly
            log.info("the engine did not warm up ahead of time: %s", exc)
        finally:
            done.set()

    threading.Thread(target=warm, name="beac-engine-warmup", daemon=True).start()


def _warm_renderer() -> None:
    """Start the figure renderer's Chromium in the background, so that the first export
    from the console does not wait for it (when Chromium is installed at all)."""
    from ..report.render import find_chromium, renderer

    if find_chromium() is None:
        return

    def warm() -> None:
        import plotly.graph_objects as go

        try:
            renderer().figure(go.Figure(), "svg", width=50, height=50)
        except Exception as exc:     # the first real export reports it properly
            log.info("the renderer did not start ahead of time: %s", exc)

    threading.Thread(target=warm, name="beac-renderer-warmup", daemon=True).start()


def _stop_renderer() -> None:
    """Close the renderer's Chromium with the server, so that none is left behind."""
    from ..report.render import renderer

    with contextlib.suppress(Exception):
        renderer().close()


def _install_features(app: FastAPI) -> None:
    @app.get("/api/features", tags=["health"],
             summary="Which console features this machine can offer, and how to turn one on")
    def features() -> dict[str, Any]:
        from ..report.render import find_chromium

        chromium = find_chromium() is not None
        return {"features": {
            "exports": {"on": chromium, "message": "" if chromium else
                        "Saving PNG/SVG and reports is off: this server has no Chromium. "
                        "Turn it on with: sudo apt-get install chromium (then restart)."},
        }}


def _install_docs(app: FastAPI) -> None:
    """/docs and /redoc with their scripts served from here (the fastapi-offline package
    ships them), as FastAPI documents for self-hosting: they work without internet."""
    import fastapi_offline
    from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html

    static = Path(fastapi_offline.__file__).parent / "static"
    app.mount("/docs-static", StaticFiles(directory=static), name="docs-static")

    # Redoc's sidebar shows its maker's logo from the maker's CDN: the page's policy keeps
    # every image local, so no request leaves a classroom's network
    local_images = {"Content-Security-Policy": "img-src 'self' data:"}

    @app.get("/docs", include_in_schema=False)
    def swagger() -> Any:
        page = get_swagger_ui_html(openapi_url=app.openapi_url or "/openapi.json",
                                   title=f"{app.title}: API",
                                   swagger_js_url="/docs-static/swagger-ui-bundle.js",
                                   swagger_css_url="/docs-static/swagger-ui.css",
                                   swagger_favicon_url="/docs-static/favicon.png")
        page.headers.update(local_images)
        return page

    @app.get("/redoc", include_in_schema=False)
    def redoc() -> Any:
        page = get_redoc_html(openapi_url=app.openapi_url or "/openapi.json",
                              title=f"{app.title}: API",
                              redoc_js_url="/docs-static/redoc.standalone.js",
                              redoc_favicon_url="/docs-static/favicon.png",
                              with_google_fonts=False)
        page.headers.update(local_images)
        return page


def _install_static(app: FastAPI) -> None:
    """The console's files and plotly.js, served from here: a classroom without
    internet still gets every page."""
    import plotly
    vendor = Path(plotly.__file__).parent / "package_data"

    @app.get("/vendor/plotly.min.js", include_in_schema=False)
    def plotly_js() -> FileResponse:
        """plotly.js from the plotly Python package: the console loads nothing from a CDN."""
        return FileResponse(vendor / "plotly.min.js", media_type="text/javascript",
                            headers={"Cache-Control": "public, max-age=86400"})

    web = Path(os.environ.get("BEAC_WEB_DIR") or Path(__file__).resolve().parents[3] / "web")
    if web.is_dir():
        # last, so that every route above wins over a file of the same name
        app.mount("/", StaticFiles(directory=web, html=True), name="web")
