"""The routes' dependencies, as ``Annotated`` aliases (the FastAPI template's way).

A route says what it needs in its signature (``sessions: SessionsDep``,
``session: ControlledSession``, ``owner: OwnerDep``) and this module is the one
place that knows where each comes from and what refusing it looks like.
"""

from __future__ import annotations

import hashlib
import secrets
from typing import Annotated

from fastapi import Depends, Header, HTTPException
from starlette.requests import HTTPConnection

from ..jobs.service import JobService
from .guards import Buckets, client_address
from .sessions import Session, SessionStore
from .settings import ServerSettings


def _settings(request: HTTPConnection) -> ServerSettings:
    cfg: ServerSettings = request.app.state.settings
    return cfg


def _sessions(request: HTTPConnection) -> SessionStore:
    store: SessionStore = request.app.state.sessions
    return store


def _jobs(request: HTTPConnection) -> JobService:
    jobs: JobService = request.app.state.jobs
    return jobs


SettingsDep = Annotated[ServerSettings, Depends(_settings)]
SessionsDep = Annotated[SessionStore, Depends(_sessions)]
JobsDep = Annotated[JobService, Depends(_jobs)]


def _address(request: HTTPConnection) -> str:
    return client_address(request.scope)


AddressDep = Annotated[str, Depends(_address)]


def owner_of(key: str) -> str:
    """What the job store keeps of a user key: a digest, never the key."""
    return hashlib.sha256(key.encode()).hexdigest()[:24]


def _owner(cfg: SettingsDep, x_api_key: Annotated[str | None, Header()] = None) -> str | None:
    """The jobs a request may see: ``None`` for all (the admin key, or no keys at all on a
    loopback server), else the digest of the user key that made them."""
    if not cfg.keys_required:
        return None
    if not (cfg.api_key or cfg.api_keys):
        raise HTTPException(403, "the job endpoints are off: the server binds beyond loopback "
                                 "and neither BEAC_API_KEY nor BEAC_API_KEYS is set")
    if x_api_key is None:
        raise HTTPException(401, "this server needs an X-API-Key header for its job endpoints")
    given = x_api_key.encode()
    if cfg.api_key and secrets.compare_digest(given, cfg.api_key.encode()):
        return None
    for k in cfg.api_keys:
        if secrets.compare_digest(given, k.encode()):
            return owner_of(k)
    raise HTTPException(401, "wrong X-API-Key")


OwnerDep = Annotated[str | None, Depends(_owner)]


def _controlled(sid: str, sessions: SessionsDep,
                x_session_token: Annotated[str | None, Header()] = None) -> Session:
    """The session ``sid`` names, for a request that changes it: its token must come along
    in ``X-Session-Token``.  A viewer id is not a session id here."""
    s = sessions.get(sid)
    if s is None:
        raise HTTPException(404, f"no session '{sid[:40]}' (it may have expired)")
    if x_session_token is None:
        raise HTTPException(403, "changing a session needs its token in the X-Session-Token "
                                 "header (a viewer link only watches)")
    if not s.is_token(x_session_token):
        raise HTTPException(403, "wrong X-Session-Token")
    s.touch()
    return s


ControlledSession = Annotated[Session, Depends(_controlled)]


def _watched(sid: str, sessions: SessionsDep) -> Session:
    found = sessions.find(sid)
    if found is None:
        raise HTTPException(404, f"no session '{sid[:40]}' (it may have expired)")
    return found[0]


WatchedSession = Annotated[Session, Depends(_watched)]


def _session_rate(request: HTTPConnection) -> Buckets:
    b: Buckets = request.app.state.session_rate
    return b


SessionRateDep = Annotated[Buckets, Depends(_session_rate)]
