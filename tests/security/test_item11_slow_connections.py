"""Item 11: connections that never finish a request ("slowloris") are closed.

uvicorn closes a keep-alive connection idle between requests, but not one that sends a
request's headers a byte at a time: two clients holding 10,000 such connections each
took every file descriptor the server may have (20,000), and every new request,
/healthz included, was refused.  Now one address holds at most
BEAC_MAX_HTTP_CONNECTIONS_PER_ADDRESS connections (the next get 503), each must send a
request's headers within BEAC_HTTP_HEADER_TIMEOUT_S (408), in at most 64 KiB (431)."""

from __future__ import annotations

import contextlib
import select
import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from secutil import Server, healthz_watch, own_server

pytestmark = pytest.mark.timeout(90)

CAP = 40
TIMEOUT_S = 2.0
OPENED = 70
ATTACKER = "127.0.0.2"
"""The slow client's address (the /healthz watch polls from 127.0.0.1)."""
PARTIAL = b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: "


@pytest.fixture(scope="module")
def server(store_env: Callable[..., dict[str, str]]) -> Iterator[Server]:
    with own_server(store_env(BEAC_MAX_HTTP_CONNECTIONS_PER_ADDRESS=str(CAP),
                              BEAC_HTTP_HEADER_TIMEOUT_S=str(TIMEOUT_S))) as srv:
        yield srv


def _connect(srv: Server) -> socket.socket:
    host, port = srv.base.rsplit(":", 1)
    s = socket.socket()
    s.bind((ATTACKER, 0))
    s.connect((host, int(port)))
    return s


def _answer(s: socket.socket) -> bytes | None:
    """The status line the server sent (b"" if it closed without one), or None while
    the connection is open and silent."""
    if not select.select([s], [], [], 0)[0]:
        return None
    try:
        return s.recv(4096).split(b"\r\n", 1)[0]
    except ConnectionResetError:
        return b""


def _fds(srv: Server) -> int:
    return len(list(Path(f"/proc/{srv.proc.pid}/fd").iterdir()))


def test_slow_connections_are_refused_past_the_cap_and_closed_in_time(server: Server) -> None:
    fds = _fds(server)
    with healthz_watch(server):
        socks = [_connect(server) for _ in range(OPENED)]
        try:
            for s in socks:
                s.sendall(PARTIAL)
            time.sleep(0.5)
            early = [_answer(s) for s in socks]
            refused = [a for a in early if a is not None]
            assert len(refused) == OPENED - CAP, early
            assert set(refused) == {b"HTTP/1.1 503 Service Unavailable"}, refused
            # the others trickle a byte a second: they do not buy time
            end = time.monotonic() + TIMEOUT_S + 1.5
            while time.monotonic() < end:
                for s, a in zip(socks, early, strict=True):
                    if a is None:
                        with contextlib.suppress(OSError):
                            s.sendall(b"a")
                time.sleep(0.25)
            late = [_answer(s) for s, a in zip(socks, early, strict=True) if a is None]
            assert None not in late, late
            assert b"HTTP/1.1 408 Request Timeout" in late, late
        finally:
            for s in socks:
                s.close()
    time.sleep(0.5)
    # the attack's connections are gone (the server opens a few files of its own meanwhile:
    # 7 in one run)
    assert _fds(server) <= fds + OPENED // 5, (fds, _fds(server))
    # the address may connect again, and a request in time is answered
    s = _connect(server)
    try:
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        s.settimeout(5)
        assert s.recv(4096).startswith(b"HTTP/1.1 200")
    finally:
        s.close()


def test_headers_past_64_kib_get_431(server: Server) -> None:
    s = _connect(server)
    try:
        s.settimeout(5)
        s.sendall(PARTIAL + b"x" * 100_000 + b"\r\n\r\n")
        assert s.recv(4096).startswith(b"HTTP/1.1 431")
    finally:
        s.close()
