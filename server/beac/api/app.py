"""The FastAPI application: health, patches, sessions, jobs (runs and sweeps).

Errors the engine raises on purpose (:class:`~beac.engine.errors.BeacError`)
become 422 responses naming the field; an unknown patch or session is 404.
Nothing from a request is evaluated as code or used as a file path: a patch
is named by its id and looked up among the files of ``patches/``.
"""

from __future__ import annotations

import math
import os
import re
import secrets
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, HTTPException, Request, WebSocket
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles

from .. import __version__
from ..engine.compile import compile_patch
from ..engine.errors import BeacError, PatchError
from ..engine.machine import Machine
from ..engine.patch import Patch, list_patches, load_patch
from ..jobs.service import JobService
from ..jobs.spec import Limits
from .jobs import jobs_router
from .schemas import SessionCreated, SessionRequest
from .sessions import SessionStore
from .settings import ServerSettings
from .stream import Live, serve_client

PATCH_ID = re.compile(r"^[A-Za-z0-9_]{1,80}$")


def _patch(patch_id: str) -> Patch:
    if not PATCH_ID.match(patch_id):
        raise HTTPException(404, f"no patch '{patch_id}'")
    try:
        p = load_patch(patch_id)
    except PatchError as exc:
        if exc.field == "patch":
            raise HTTPException(404, f"no patch '{patch_id}'") from None
        raise
    if p.kind != "patch":
        raise HTTPException(404, f"'{patch_id}' is a sub-circuit, not a runnable patch")
    return p


def _patch_or_error(patch_id: Any) -> Patch:
    """_patch for the websocket: a BeacError instead of an HTTP error."""
    if not isinstance(patch_id, str):
        raise BeacError("'patch' must be a patch id", field="patch")
    try:
        return _patch(patch_id)
    except HTTPException as exc:
        raise BeacError(str(exc.detail), field="patch") from None


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else x


def create_app(settings: ServerSettings | None = None) -> FastAPI:
    cfg = settings or ServerSettings()
    jobs = JobService(cfg.store_dir, Limits(cfg.max_sweep_points, cfg.max_run_computer_s,
                                            cfg.max_run_samples),
                      max_active=cfg.max_active_jobs, workers=cfg.workers,
                      dask=cfg.dask_address)

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        jobs.resume()          # carry on with what a previous process left unfinished
        yield
        jobs.close()

    app = FastAPI(title="BEAC console", version=__version__, lifespan=lifespan,
                  description="A virtual Boeing Electronic Analog Computer running the "
                              "circuits of Plow (1959).")
    store = SessionStore(cfg.max_sessions, cfg.session_idle_s)
    app.state.jobs = jobs
    app.state.settings = cfg
    app.state.sessions = store

    @app.exception_handler(BeacError)
    async def beac_error(_: Request, exc: BeacError) -> JSONResponse:
        loc = ["body"] + [x for x in (exc.element, exc.field) if x]
        return JSONResponse(status_code=422, content={"detail": [
            {"loc": loc, "msg": exc.message, "type": type(exc).__name__, "source": exc.source}]})

    @app.get("/healthz")
    def healthz() -> dict[str, Any]:
        return {"status": "ok", "version": __version__, "sessions": len(store)}

    @app.get("/api/patches")
    def patches() -> list[dict[str, str]]:
        return [{"id": p.id, "title": p.title, "figure": p.figure, "group": p.group,
                 "section": p.section, "description": p.description} for p in list_patches()]

    @app.get("/api/patches/{patch_id}")
    def patch_detail(patch_id: str) -> dict[str, Any]:
        p = _patch(patch_id)
        net = compile_patch(p)
        ns = net.namespace()
        pots = net.pot_values()
        chans = net.channels()
        return {
            "id": p.id, "title": p.title, "figure": p.figure, "group": p.group,
            "section": p.section, "description": p.description, "equations": p.equations,
            "alpha_t": ns.alpha_t,
            "elements": [{"id": e.id, "type": e.type, "meaning": e.fields.get("meaning", "")}
                         for e in p.elements.values()],
            "pots": [{"name": k, "setting": pots[k], "meaning": v.meaning,
                      "expression": v.setting if isinstance(v.setting, str) else None}
                     for k, v in p.pots.items()],
            "parameters": [{"name": k, "value": f"{ns[k]:~g}", "meaning": v.meaning}
                           for k, v in p.parameters.items()],
            "channels": [{"name": c.name, "element": c.element, "unit": c.unit,
                          "per_volt": c.factor, "label": c.label} for c in chans.values()],
            "relays": p.relays, "amplifiers": p.amplifiers,
            "hardware_errors": {eid: f for eid, f in net.error_values().items()},
            "plot": p.plot, "checks": p.checks, "metrics": list(p.metrics),
        }

    app.include_router(jobs_router(cfg, jobs, store))

    @app.post("/api/sessions", status_code=201)
    def create_session(req: SessionRequest) -> SessionCreated:
        p = _patch(req.patch)
        m = Machine(p, mode="RESET")
        if req.settings:
            m.assign(dict(req.settings))
        s = store.add(m)
        if s is None:
            raise HTTPException(503, f"all {cfg.max_sessions} sessions are in use; try later")
        return SessionCreated(id=s.id, token=s.token, patch=p.id, mode=m.mode)

    @app.get("/api/sessions/{sid}")
    def get_session(sid: str) -> dict[str, Any]:
        s = store.get(sid)
        if s is None:
            raise HTTPException(404, f"no session '{sid}' (it may have expired)")
        with s.lock:
            st = s.state()
        st["lamps"] = {k: _finite(v) for k, v in st["lamps"].items()}
        return st

    @app.delete("/api/sessions/{sid}", status_code=204)
    async def delete_session(sid: str) -> None:
        s = store.remove(sid)
        if s is None:
            raise HTTPException(404, f"no session '{sid}'")
        if s.live is not None:
            await s.live.stop()

    @app.post("/api/sessions/{sid}/disconnect", status_code=204)
    async def disconnect_session(sid: str, token: str) -> None:
        """Close every websocket of the session (its clients reconnect); needs its token."""
        s = store.get(sid)
        if s is None:
            raise HTTPException(404, f"no session '{sid}'")
        if not secrets.compare_digest(token, s.token):
            raise HTTPException(403, "wrong token")
        if s.live is not None:
            await s.live.stop(code=1012, reason="closed by the server; reconnect")

    @app.websocket("/ws/sessions/{sid}")
    async def session_socket(ws: WebSocket, sid: str) -> None:
        origin = ws.headers.get("origin")
        if origin is not None:
            host = ws.headers.get("host", "")
            same = origin.split("://", 1)[-1] == host
            if not same and origin not in cfg.allowed_origins:
                await ws.close(code=1008, reason="origin not allowed")
                return
        s = store.get(sid)
        if s is None:
            await ws.close(code=4404, reason=f"no session '{sid}'")
            return
        if s.live is None:
            s.live = Live(s, cfg)
        if len(s.live.clients) >= cfg.max_clients_per_session:
            await ws.close(code=1013, reason="too many clients on this session")
            return
        token = ws.query_params.get("token")
        controller = token is not None and secrets.compare_digest(token, s.token)
        if token is not None and not controller:
            await ws.close(code=1008, reason="wrong token")
            return
        await ws.accept()
        await serve_client(s.live, ws, controller, cfg)

    @app.get("/vendor/plotly.min.js", include_in_schema=False)
    def plotly_js() -> FileResponse:
        """plotly.js from the plotly Python package: the console loads nothing from a CDN."""
        import plotly
        path = Path(plotly.__file__).parent / "package_data" / "plotly.min.js"
        return FileResponse(path, media_type="text/javascript",
                            headers={"Cache-Control": "public, max-age=86400"})

    web = Path(os.environ.get("BEAC_WEB_DIR") or Path(__file__).resolve().parents[3] / "web")
    if web.is_dir():
        # last, so that every route above wins over a file of the same name
        app.mount("/", StaticFiles(directory=web, html=True), name="web")
    return app
