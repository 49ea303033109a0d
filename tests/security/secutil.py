"""Helpers of the security suite: servers, the /healthz watcher, RSS, sessions.

Every attack runs against a real ``beac serve`` on 127.0.0.1, is bounded in
count and time, and runs inside :func:`healthz_watch`, which polls
``/healthz`` every 0.1 s from another thread and fails the test if any poll
took longer than 0.5 s (the issue asks for exactly this).  Tests that may
wedge a server start their own (``fresh_server``) so that the shared one
stays usable; a server that stopped answering is killed with SIGKILL.
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from beac.api.local import running_server, stop_group

HEALTHZ_LIMIT_S = 0.5
"""Longest a /healthz poll may take while an attack runs."""
POLL_EVERY_S = 0.1
RSS_BOUND_MB = 150.0
"""The shared server's RSS after the whole suite may exceed its RSS before by this much."""
RSS_PEAK_BOUND_MB = 250.0
"""... and its highest RSS during the suite (one refused 300 MB body must not show)."""
REPO = Path(__file__).resolve().parents[2]


@dataclass
class Server:
    """A running ``beac serve``: ``host:port`` and its process."""

    base: str
    proc: subprocess.Popen[bytes]

    @property
    def http(self) -> str:
        return f"http://{self.base}"

    @property
    def ws(self) -> str:
        return f"ws://{self.base}"

    def rss_mb(self) -> float:
        return rss_mb(self.proc.pid)

    def healthy(self) -> bool:
        try:
            return httpx.get(f"{self.http}/healthz", timeout=1.0).status_code == 200
        except httpx.HTTPError:
            return False


def rss_mb(pid: int) -> float:
    """VmRSS of a process in MB (from /proc), 0 when it is gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return 0.0
    for line in text.splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return 0.0


POLLER = """
import sys, time, http.client, urllib.parse
u = urllib.parse.urlsplit(sys.argv[1]); every = float(sys.argv[2])
while True:
    t0 = time.monotonic()
    try:
        c = http.client.HTTPConnection(u.hostname, u.port, timeout=1.0)
        c.request("GET", u.path); st = c.getresponse().status; c.close()
        line = f"{time.monotonic() - t0:.4f} {st}"
    except Exception as exc:
        line = f"{time.monotonic() - t0:.4f} {type(exc).__name__}"
    print(line, flush=True)
    time.sleep(max(0.0, every - (time.monotonic() - t0)))
"""
"""The poller runs in its own process, so that what it measures is the server's answer,
not the wait for the test process's GIL while an attack thread builds its payload."""


@dataclass
class HealthWatch:
    """Polls /healthz every 0.1 s from a process of its own; a poll that fails counts
    as too slow."""

    url: str
    polls: list[float] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _polled: threading.Condition = field(default_factory=threading.Condition)

    def run(self) -> None:
        proc = subprocess.Popen([sys.executable, "-c", POLLER, self.url, str(POLL_EVERY_S)],
                                stdout=subprocess.PIPE, text=True)
        try:
            assert proc.stdout is not None
            for line in proc.stdout:
                took_s, status = line.split()
                took = float(took_s)
                if status != "200":
                    self.failures.append(f"/healthz: {status} after {took:.2f} s")
                with self._polled:
                    self.polls.append(took)
                    self._polled.notify_all()
                if self._stop.is_set():
                    break
        finally:
            proc.kill()
            proc.wait(timeout=5)
            if proc.stdout is not None:
                proc.stdout.close()

    def wait_polls(self, n: int, timeout: float = 3.0) -> None:
        """Wait until ``n`` more polls have been answered (or have failed)."""
        with self._polled:
            target = len(self.polls) + n
            self._polled.wait_for(lambda: len(self.polls) >= target, timeout)

    def stop(self) -> None:
        self._stop.set()

    def report(self) -> str:
        slow = [p for p in self.polls if p > HEALTHZ_LIMIT_S]
        worst = max(self.polls, default=0.0)
        return (f"{len(self.polls)} /healthz polls, {len(slow)} slower than "
                f"{HEALTHZ_LIMIT_S} s (worst {worst:.2f} s); {self.failures[:3]}")


@contextlib.contextmanager
def healthz_watch(server: Server) -> Iterator[HealthWatch]:
    """Run the body as an attack: /healthz must answer every 0.1 s poll within 0.5 s,
    from a poll before the attack to two polls after it."""
    w = HealthWatch(f"{server.http}/healthz")
    t = threading.Thread(target=w.run, daemon=True)
    t.start()
    w.wait_polls(1)
    try:
        yield w
        w.wait_polls(2)
    finally:
        w.stop()
        t.join(timeout=5)
    assert w.polls, "the /healthz watcher made no poll"
    assert not w.failures and max(w.polls) <= HEALTHZ_LIMIT_S, w.report()


@contextlib.contextmanager
def own_server(env: dict[str, str] | None = None) -> Iterator[Server]:
    """A server of its own; killed outright when it no longer answers (a wedged
    server may ignore SIGTERM)."""
    with running_server(env) as (base, proc):
        srv = Server(base, proc)
        try:
            yield srv
        finally:
            if not srv.healthy():
                stop_group(proc, signal.SIGKILL)


class ServerPool:
    """One server for a module's tests, replaced when a test left it unresponsive."""

    def __init__(self, env: dict[str, str]) -> None:
        self.env = env
        self._stack = contextlib.ExitStack()
        self.server: Server | None = None

    def get(self) -> Server:
        if self.server is not None and not self.server.healthy():
            self.close()
        if self.server is None:
            self._stack = contextlib.ExitStack()
            self.server = self._stack.enter_context(own_server(self.env))
        return self.server

    def close(self) -> None:
        self._stack.close()
        self.server = None

    def recycle(self) -> None:
        """Kill the server (work a test left running must not slow the next test)."""
        if self.server is not None:
            stop_group(self.server.proc, signal.SIGKILL)
        self.close()



def create_session(srv: Server, patch: str = "fig06_mass_spring",
                   settings: dict[str, Any] | None = None) -> dict[str, Any]:
    """POST /api/sessions; waits out a 429 (creation is rate-limited per address)."""
    for _ in range(4):
        r = httpx.post(f"{srv.http}/api/sessions",
                       json={"patch": patch, "settings": settings or {}}, timeout=20)
        if r.status_code == 429:
            time.sleep(min(float(r.headers.get("Retry-After", "1")), 5.0))
            continue
        assert r.status_code == 201, r.text
        return dict(r.json())
    raise AssertionError("session creation stayed rate-limited for the whole wait")


def delete_session(srv: Server, s: dict[str, Any]) -> None:
    """Delete a session as its controller (frees the shared server's session slots)."""
    with contextlib.suppress(httpx.HTTPError):
        httpx.delete(f"{srv.http}/api/sessions/{s['id']}",
                     headers={"X-Session-Token": s["token"]}, timeout=5)


@dataclass
class WsOutcome:
    """How a websocket handshake ended: a hello, a close code, or an HTTP status."""

    kind: str                      # "hello", "close" or "http"
    code: int | None = None
    hello: dict[str, Any] | None = None
    ws: Any = None


async def ws_open(server: Server, path: str, host: str | None = None,
                  origin: str | None = None, timeout: float = 5.0,
                  keep: bool = False) -> WsOutcome:
    """Open a websocket to the server (optionally claiming another Host) and read up to
    its hello.  With ``keep`` the caller closes ``ws`` (in the same event loop)."""
    import asyncio
    import json
    import socket

    import websockets
    from websockets.exceptions import ConnectionClosed, InvalidStatus

    ip, port = server.base.rsplit(":", 1)
    sock = socket.create_connection((ip, int(port)), timeout=timeout)
    sock.setblocking(False)
    uri = f"ws://{host or server.base}{path}"
    try:
        ws = await websockets.connect(uri, sock=sock, origin=origin,  # type: ignore[arg-type]
                                      open_timeout=timeout, close_timeout=1, max_size=None)
    except InvalidStatus as exc:
        return WsOutcome("http", exc.response.status_code)
    try:
        while True:
            msg = await asyncio.wait_for(ws.recv(), timeout)
            if isinstance(msg, str) and json.loads(msg).get("type") == "hello":
                if not keep:
                    await ws.close()
                return WsOutcome("hello", hello=json.loads(msg), ws=ws if keep else None)
    except ConnectionClosed as exc:
        return WsOutcome("close", exc.rcvd.code if exc.rcvd else None)


def fig06_text() -> str:
    return (REPO / "patches" / "fig06_mass_spring.toml").read_text(encoding="utf-8")


@contextlib.contextmanager
def rss_growth(server: Server, every_s: float = 0.02) -> Iterator[list[float]]:
    """Sample the server's RSS while the body runs; yields a list that holds, after the
    block, [RSS before, peak RSS] in MB."""
    before = server.rss_mb()
    peak = [before]
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            peak[0] = max(peak[0], server.rss_mb())
            stop.wait(every_s)

    t = threading.Thread(target=sample, daemon=True)
    t.start()
    out: list[float] = []
    try:
        yield out
    finally:
        stop.set()
        t.join(timeout=5)
        out.extend([before, max(peak[0], server.rss_mb())])
