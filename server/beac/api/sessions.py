"""Sessions: one simulated machine each, held in memory, with two kinds of key.

A session has an ``id`` and a ``token``, which together control it, and a
separate ``viewer`` id for the read-only link shown to a class.  The viewer
id names the same session but can never be turned into control: it is not
derived from the id or the token, and no route that changes a session takes
it.

A session lives while its controller does: it expires ``idle_s`` after a
controller was last connected or sent anything, whoever else is watching.
Each client address may hold a bounded number of sessions.

``Session.lock`` is an :class:`asyncio.Lock` that every change of the machine
and every read of its state holds (the stream's chunks included), so a REST
call never sees a machine half way through a chunk.
"""

from __future__ import annotations

import asyncio
import secrets
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from ..engine.machine import Machine


@dataclass(eq=False)
class Session:
    id: str
    token: str
    viewer: str
    machine: Machine
    owner: str = "unknown"                  # the client address that made it
    created: float = field(default_factory=time.monotonic)
    active: float = field(default_factory=time.monotonic)   # last controller activity
    lock: asyncio.Lock = field(default_factory=asyncio.Lock)
    live: Any = None

    def is_token(self, token: str | None) -> bool:
        return token is not None and secrets.compare_digest(token.encode(), self.token.encode())

    def touch(self) -> None:
        self.active = time.monotonic()

    @property
    def controller_connected(self) -> bool:
        return self.live is not None and any(c.controller for c in self.live.clients)

    def state(self) -> dict[str, Any]:
        m = self.machine
        return {
            "id": self.viewer, "patch": m.patch.id, "mode": m.mode, "t_computer": m.t,
            "t_real": m.t_real, "alpha_t": m.alpha_t, "pots": m.pot_values(),
            "relays": m.relays, "lamps": m.lamps, "halted": m.sim.halted,
            "clients": [] if self.live is None else [
                {"controller": c.controller, "queued_bytes": c.queued_bytes,
                 "frames_dropped": c.dropped} for c in self.live.clients],
            "streaming": self.live is not None and self.live.running,
        }


class SessionStore:
    def __init__(self, max_sessions: int, idle_s: float, per_address: int) -> None:
        self.max_sessions = max_sessions
        self.idle_s = idle_s
        self.per_address = per_address
        self._sessions: dict[str, Session] = {}
        self._viewers: dict[str, Session] = {}

    def expired(self) -> list[Session]:
        """Remove and return the sessions whose controller has been away ``idle_s``."""
        now = time.monotonic()
        gone = []
        for s in list(self._sessions.values()):
            if s.controller_connected:
                s.active = now
            elif now - s.active > self.idle_s:
                gone.append(self._drop(s))
        return gone

    def full(self, owner: str) -> str | None:
        """Why ``owner`` may not open another session now (None: it may)."""
        if len(self._sessions) >= self.max_sessions:
            return f"all {self.max_sessions} sessions are in use; try again later"
        if sum(1 for s in self._sessions.values() if s.owner == owner) >= self.per_address:
            return (f"this address already holds {self.per_address} sessions: close one (or "
                    f"let it expire after {self.idle_s:g} s) first")
        return None

    def add(self, machine: Machine, owner: str) -> Session | str:
        """A new session, or the reason there is none."""
        why = self.full(owner)
        if why is not None:
            return why
        s = Session(secrets.token_urlsafe(12), secrets.token_urlsafe(24),
                    secrets.token_urlsafe(12), machine, owner)
        self._sessions[s.id] = s
        self._viewers[s.viewer] = s
        return s

    def get(self, sid: str) -> Session | None:
        """The session whose controller id is ``sid`` (never a viewer id)."""
        return self._sessions.get(sid)

    def find(self, key: str) -> tuple[Session, bool] | None:
        """(session, named by its controller id) for a controller or a viewer id."""
        s = self._sessions.get(key)
        if s is not None:
            return s, True
        s = self._viewers.get(key)
        return None if s is None else (s, False)

    def remove(self, sid: str) -> Session | None:
        s = self._sessions.get(sid)
        return None if s is None else self._drop(s)

    def _drop(self, s: Session) -> Session:
        self._sessions.pop(s.id, None)
        self._viewers.pop(s.viewer, None)
        return s

    def __len__(self) -> int:
        return len(self._sessions)

    def __iter__(self) -> Iterator[Session]:
        return iter(list(self._sessions.values()))
