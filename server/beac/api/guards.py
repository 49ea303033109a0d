"""What stands between the network and the application: hosts, origins, sizes, rates.

A console server on a classroom network is reached by every student with a
viewer link, and a server on loopback is reached by every page its operator
visits (DNS rebinding: a page of ``evil.example`` whose name now resolves to
127.0.0.1).  So, before any route runs:

- the ``Host`` header must name this server (loopback addresses and
  ``localhost`` by default, plus ``BEAC_ALLOWED_HOSTS``), or the request gets
  421 Misdirected Request: a rebound name never reaches the API;
- a browser ``Origin`` on a websocket or on a request that changes something
  must be one of those hosts or in ``BEAC_ALLOWED_ORIGINS`` (403);
- a request body larger than ``BEAC_MAX_BODY_BYTES`` is refused with 413 as
  soon as its ``Content-Length`` (or, streamed, its running count) says so,
  before it is held in memory.

"Loopback" is an address question, decided by :mod:`ipaddress`, never by a
name's prefix: ``127.attacker.example`` is a name, not a loopback address.

The rate limits are token buckets (:class:`Bucket`), kept per connection and
per client address (:class:`Buckets`, bounded in size).
"""

from __future__ import annotations

import ipaddress
import json
import time
from collections import OrderedDict
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any
from urllib.parse import urlsplit

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
WS_FORBIDDEN = 4403
"""Close code of a websocket refused for its Host or Origin (see docs/protocol.md)."""


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and for loopback addresses (127.0.0.0/8, ::1)."""
    name = host.strip().lower().rstrip(".")
    if name == "localhost":
        return True
    try:
        return ipaddress.ip_address(name.strip("[]")).is_loopback
    except ValueError:
        return False


def split_host(value: str) -> str:
    """The host part of a ``Host`` header value (``[::1]:8000`` → ``::1``)."""
    value = value.strip().lower()
    if value.startswith("["):
        return value[1:value.find("]")] if "]" in value else value
    if value.count(":") == 1:
        return value.split(":", 1)[0]
    return value


class HostPolicy:
    """Which ``Host`` names and browser origins this server answers to."""

    def __init__(self, allowed_hosts: list[str], allowed_origins: list[str],
                 bind_host: str) -> None:
        self.any_host = "*" in allowed_hosts
        self.hosts = {h.strip().lower().rstrip(".") for h in allowed_hosts if h != "*"}
        wildcard = bind_host in ("0.0.0.0", "::", "")
        if not wildcard and not is_loopback(bind_host):
            self.hosts.add(bind_host.lower())
        self.origins = {o.strip().rstrip("/").lower() for o in allowed_origins}

    def host_ok(self, host_header: str | None) -> bool:
        if self.any_host:
            return True
        if not host_header:
            return False
        host = split_host(host_header).rstrip(".")
        return is_loopback(host) or host in self.hosts

    def origin_ok(self, origin: str) -> bool:
        o = origin.strip().rstrip("/").lower()
        if o in self.origins:
            return True
        parts = urlsplit(o)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            return False                  # "null", file:, extensions: never a page of ours
        return is_loopback(parts.hostname) or parts.hostname in self.hosts


def _header(scope: Scope, name: bytes) -> str | None:
    for k, v in scope.get("headers", []):
        if k == name:
            return str(v.decode("latin-1"))
    return None


async def _refuse_http(send: Send, status: int, message: str) -> None:
    body = json.dumps({"detail": message}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": body})


async def _refuse_ws(receive: Receive, send: Send, code: int, reason: str) -> None:
    """Accept, then close with ``code``: a browser sees the code, not a bare HTTP 403."""
    msg = await receive()
    if msg["type"] != "websocket.connect":
        return
    await send({"type": "websocket.accept"})
    await send({"type": "websocket.close", "code": code, "reason": reason[:120]})


class EdgeGuard:
    """ASGI middleware: Host and Origin checks, and the request-body size limit."""

    def __init__(self, app: ASGIApp, policy: HostPolicy, max_body_bytes: int) -> None:
        self.app = app
        self.policy = policy
        self.max_body = max_body_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        host = _header(scope, b"host")
        if not self.policy.host_ok(host):
            msg = (f"this server does not answer to the host name {host!r}: use its address, "
                   "or add the name to BEAC_ALLOWED_HOSTS")
            if kind == "websocket":
                await _refuse_ws(receive, send, WS_FORBIDDEN, "host not allowed")
            else:
                await _refuse_http(send, 421, msg)
            return
        origin = _header(scope, b"origin")
        checks_origin = kind == "websocket" or scope.get("method") in UNSAFE_METHODS
        if origin is not None and checks_origin and not self.policy.origin_ok(origin):
            if kind == "websocket":
                await _refuse_ws(receive, send, WS_FORBIDDEN, "origin not allowed")
            else:
                await _refuse_http(send, 403, f"requests from the page at {origin[:100]!r} are "
                                   "not allowed: add its origin to BEAC_ALLOWED_ORIGINS")
            return
        if kind == "http":
            await self._http(scope, receive, send)
        else:
            await self.app(scope, receive, send)

    async def _http(self, scope: Scope, receive: Receive, send: Send) -> None:
        limit = self.max_body
        too_large = (f"the request body is larger than {limit} bytes "
                     "(BEAC_MAX_BODY_BYTES)")
        length = _header(scope, b"content-length")
        if length is not None:
            try:
                declared = int(length)
            except ValueError:
                await _refuse_http(send, 400, "Content-Length is not a number")
                return
            if declared > limit:
                await _refuse_http(send, 413, too_large)
                return
        seen = 0
        started = refused = False

        async def counted() -> Message:
            # past the limit: answer 413 now and tell the app the client has gone, so it
            # stops reading (whatever it then tries to send is dropped)
            nonlocal seen, refused
            if refused:
                return {"type": "http.disconnect"}
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > limit:
                    refused = True
                    if not started:
                        await _refuse_http(send, 413, too_large)
                    return {"type": "http.disconnect"}
            return msg

        async def watched(msg: Message) -> None:
            nonlocal started
            if refused:
                return
            if msg["type"] == "http.response.start":
                started = True
            await send(msg)

        await self.app(scope, counted, watched)


class Bucket:
    """A token bucket: ``rate`` tokens a second, at most ``burst`` saved up."""

    __slots__ = ("rate", "burst", "tokens", "stamp")

    def __init__(self, rate: float, burst: float) -> None:
        self.rate = rate
        self.burst = burst
        self.tokens = burst
        self.stamp = time.monotonic()

    def take(self, n: float = 1.0) -> bool:
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.stamp) * self.rate)
        self.stamp = now
        if self.tokens < n:
            return False
        self.tokens -= n
        return True

    def retry_after(self, n: float = 1.0) -> float:
        return max(0.0, (n - self.tokens) / self.rate)


class Buckets:
    """One :class:`Bucket` per key (a client address), the least recently used dropped
    past ``max_keys`` so that many addresses cannot grow the table without bound."""

    def __init__(self, rate: float, burst: float, max_keys: int = 4096) -> None:
        self.rate = rate
        self.burst = burst
        self.max_keys = max_keys
        self._b: OrderedDict[str, Bucket] = OrderedDict()

    def get(self, key: str) -> Bucket:
        b = self._b.get(key)
        if b is None:
            b = self._b[key] = Bucket(self.rate, self.burst)
            while len(self._b) > self.max_keys:
                self._b.popitem(last=False)
        else:
            self._b.move_to_end(key)
        return b

    def take(self, key: str, n: float = 1.0) -> bool:
        return self.get(key).take(n)


def client_address(scope: Scope) -> str:
    client = scope.get("client")
    return str(client[0]) if client else "unknown"
