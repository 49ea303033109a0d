"""Sessions: one simulated machine each, held in memory with a control token."""

from __future__ import annotations

import secrets
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from ..engine.machine import Machine


@dataclass
class Session:
    id: str
    token: str
    machine: Machine
    created: float = field(default_factory=time.monotonic)
    touched: float = field(default_factory=time.monotonic)
    lock: threading.Lock = field(default_factory=threading.Lock)
    live: Any = None

    def state(self) -> dict[str, Any]:
        m = self.machine
        return {
            "id": self.id, "patch": m.patch.id, "mode": m.mode, "t_computer": m.t,
            "t_real": m.t_real, "alpha_t": m.alpha_t, "pots": m.pot_values(),
            "relays": m.relays, "lamps": m.lamps, "halted": m.sim.halted,
            "clients": [] if self.live is None else [
                {"controller": c.controller, "queued_bytes": c.queued_bytes,
                 "frames_dropped": c.dropped} for c in self.live.clients],
            "streaming": self.live is not None and self.live.task is not None,
        }


class SessionStore:
    def __init__(self, max_sessions: int, idle_s: float) -> None:
        self.max_sessions = max_sessions
        self.idle_s = idle_s
        self._sessions: dict[str, Session] = {}
        self._lock = threading.Lock()

    def expire(self) -> None:
        now = time.monotonic()
        with self._lock:
            for s in list(self._sessions.values()):
                watched = s.live is not None and s.live.clients
                if watched:
                    s.touched = now
                elif now - s.touched > self.idle_s:
                    del self._sessions[s.id]

    def add(self, machine: Machine) -> Session | None:
        self.expire()
        with self._lock:
            if len(self._sessions) >= self.max_sessions:
                return None
            s = Session(secrets.token_urlsafe(9), secrets.token_urlsafe(24), machine)
            self._sessions[s.id] = s
            return s

    def get(self, sid: str) -> Session | None:
        self.expire()
        s = self._sessions.get(sid)
        if s is not None:
            s.touched = time.monotonic()
        return s

    def remove(self, sid: str) -> Session | None:
        with self._lock:
            return self._sessions.pop(sid, None)

    def __len__(self) -> int:
        return len(self._sessions)
