"""Console sessions: make one, watch it, change it, and its websocket.

Reading a session takes its id or its viewer id; every route that changes a
session takes its id and its token (``X-Session-Token``), so a viewer link
can only watch.  The websocket's refusals are close codes sent after the
handshake (see docs/protocol.md), so a browser can tell them apart.
"""

from __future__ import annotations

import asyncio
import json
import math
from typing import Any

from fastapi import APIRouter, HTTPException, WebSocket
from fastapi.responses import JSONResponse

from ...engine.machine import Machine
from ...jobs.points import compiled
from ...jobs.spec import RunJobRequest
from ..deps import (
    AddressDep,
    ControlledSession,
    JobsDep,
    OwnerDep,
    SessionRateDep,
    SessionsDep,
    SettingsDep,
    WatchedSession,
)
from ..guards import client_address
from ..schemas import SessionCreated, SessionRequest, SettingsChange, errors
from ..stream import WS_FORBIDDEN, WS_TOO_MANY, WS_UNKNOWN, Doorman, Live, serve_client
from .jobs import submit
from .patches import found

router = APIRouter(tags=["sessions"])


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else x


def session_assignments(settings: Any) -> dict[str, Any]:
    """A machine's settings as NAME: VALUE assignments (what ``--set`` takes)."""
    out: dict[str, Any] = dict(settings.pots)
    for name, val in settings.params.items():
        out[name] = f"{val:~}" if hasattr(val, "units") else val
    if settings.all_errors is not None:
        out["errors"] = "on" if settings.all_errors else "off"
    for eid, fields in settings.errors.items():
        for k, v in fields.items():
            out[f"{eid}.errors" if k == "enabled" else f"{eid}.{k}"] = (
                ("on" if v else "off") if k == "enabled" else v)
    return out


@router.post("/api/sessions", status_code=201, responses=errors(400, 404, 413, 422, 429, 503))
async def create_session(req: SessionRequest, sessions: SessionsDep, rate: SessionRateDep,
                         address: AddressDep) -> Any:
    bucket = rate.get(address)
    if not bucket.take():
        return JSONResponse({"detail": "too many new sessions from this address: try again "
                             "in a minute"}, status_code=429,
                            headers={"Retry-After": str(math.ceil(bucket.retry_after()))})
    why = sessions.full(address)
    if why is not None:                 # before the machine is built, not after
        raise HTTPException(503, why)
    # the library patch's compiled network is shared (the batch runs' cache): a session
    # costs its own settings and buffers, not a compile (about 30 ms of pescara's)
    patch, net = found(lambda pid: compiled(pid, None), req.patch)
    m = await asyncio.to_thread(lambda: Machine(patch, network=net, assignments=req.settings,
                                                 mode="RESET"))
    s = sessions.add(m, address)
    if isinstance(s, str):
        raise HTTPException(503, s)
    return SessionCreated(id=s.id, token=s.token, viewer=s.viewer, patch=m.patch.id,
                          mode=m.mode)


@router.get("/api/sessions/{sid}", responses=errors(404),
            summary="A session's state (its id or its viewer id)")
async def get_session(session: WatchedSession) -> dict[str, Any]:
    async with session.lock:
        st = session.state()
    st["lamps"] = {k: _finite(v) for k, v in st["lamps"].items()}
    return st


@router.delete("/api/sessions/{sid}", status_code=204, responses=errors(403, 404))
async def delete_session(session: ControlledSession, sessions: SessionsDep) -> None:
    sessions.remove(session.id)
    if session.live is not None:
        await session.live.stop()


@router.post("/api/sessions/{sid}/disconnect", status_code=204, responses=errors(403, 404))
async def disconnect_session(session: ControlledSession) -> None:
    """Close every websocket of the session (its clients reconnect)."""
    if session.live is not None:
        await session.live.stop(code=1012, reason="closed by the server; reconnect")


@router.put("/api/sessions/{sid}/settings", responses=errors(400, 403, 404, 413, 422),
            summary="Set pots, parameters or hardware errors (as the websocket's 'set')")
async def put_settings(change: SettingsChange, session: ControlledSession) -> dict[str, Any]:
    async with session.lock:
        session.machine.assign(change.values)
        pots = session.machine.pot_values()
    if session.live is not None:
        session.live.broadcast("settings", session.live.settings_message())
        session.live.broadcast("state", session.live.state())
    return {"pots": pots, "t_computer": session.machine.t}


@router.post("/api/sessions/{sid}/report", status_code=202,
             responses=errors(401, 403, 404, 409, 422, 429),
             summary="Queue a run of a session's patch and settings, for its report")
async def session_report(session: ControlledSession, jobs: JobsDep, owner: OwnerDep,
                         cfg: SettingsDep) -> Any:
    """The run starts from RESET with the session's present settings and lasts as long
    as the session has run (or the patch's default duration if it has not), but never
    longer than a run may: a long demo gets a report of a run as long as the cap allows,
    whose figures are its last cycles, instead of a refusal.  Its samples are spaced so
    that the run stays within the samples a run may compute."""
    async with session.lock:
        m = session.machine
        until = min(m.t, cfg.max_run_computer_s) if m.t > 0 else None
        dt = float(m.options.sample_dt)
        sample_dt = None
        if until is not None and until / dt > cfg.max_run_samples:
            sample_dt = dt * math.ceil(until / dt / cfg.max_run_samples)
        req = RunJobRequest(patch=m.patch.id, settings=session_assignments(m.settings),
                            until=until, sample_dt=sample_dt)
        session_t = m.t
    resp = await submit(jobs, req, None, owner, "/api/runs")
    if until is not None and until < session_t:
        body = json.loads(bytes(resp.body))
        body["note"] = (f"The session has run {session_t:.0f} s of computer time and a run "
                        f"may take {cfg.max_run_computer_s:g} s: the report runs {until:.0f} s "
                        "from RESET with the present settings, and its diagrams are that "
                        "run's last cycles.")
        return JSONResponse(body, status_code=resp.status_code,
                            headers={"Location": resp.headers["location"]})
    return resp


@router.websocket("/ws/sessions/{sid}")
async def session_socket(ws: WebSocket, sid: str, sessions: SessionsDep,
                         cfg: SettingsDep) -> None:
    doorman: Doorman = ws.app.state.doorman
    address = client_address(ws.scope)
    found = sessions.find(sid)
    token = ws.query_params.get("token")
    await ws.accept()
    if found is None:
        await ws.close(code=WS_UNKNOWN, reason="no such session (it may have expired)")
        return
    s, by_id = found
    controller = token is not None and by_id and s.is_token(token)
    if token is not None and not controller:
        await ws.close(code=WS_FORBIDDEN, reason="wrong token")
        return
    if s.live is None:
        s.live = Live(s, cfg)
    watchers = sum(1 for c in s.live.clients if not c.controller)
    room = cfg.max_clients_per_session - (0 if controller else 1)   # the controller's seat
    if len(s.live.clients) >= cfg.max_clients_per_session or (not controller and
                                                               watchers >= room):
        await ws.close(code=WS_TOO_MANY, reason="too many clients on this session")
        return
    if not doorman.admit(address):
        await ws.close(code=WS_TOO_MANY, reason="too many connections from this address")
        return
    try:
        if controller:
            s.touch()
        await serve_client(s.live, ws, controller, cfg, doorman, address)
    finally:
        doorman.leave(address)
