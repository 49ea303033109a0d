"""The HTTP connections the server accepts: each must finish a request's headers within
``http_header_timeout_s``, in at most :data:`MAX_HEADER_BYTES`, and one client address may
hold at most ``max_http_connections_per_address`` of them at once.

uvicorn closes a keep-alive connection left idle between requests
(``timeout_keep_alive``), but not one that opens and then sends nothing, or a request's
headers a byte every few seconds.  Held open by the thousand from one client
("slowloris"), such connections took every file descriptor the process may have
(20,000), and from then on every new request, ``/healthz`` included, was refused
while the server logged nothing.  A websocket is counted until its upgrade; from then on
the app's own limit per address (``max_connections_per_address``) counts it.
"""

from __future__ import annotations

import asyncio
from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol


def _reply(status: str, text: str) -> bytes:
    body = text.encode()
    return (f"HTTP/1.1 {status}\r\ncontent-type: text/plain; charset=utf-8\r\n"
            f"content-length: {len(body)}\r\nconnection: close\r\n\r\n").encode() + body


TOO_MANY = _reply("503 Service Unavailable",
                  "too many open connections from this address: close some and retry "
                  "(BEAC_MAX_HTTP_CONNECTIONS_PER_ADDRESS)\n")
MAX_HEADER_BYTES = 64 * 1024
"""The most a request's line and headers may take (httptools itself sets no limit)."""
TOO_BIG = _reply("431 Request Header Fields Too Large",
                 f"the request's line and headers are longer than {MAX_HEADER_BYTES >> 10} "
                 "KiB\n")
TOO_SLOW = _reply("408 Request Timeout",
                  "the request's headers did not arrive in time "
                  "(BEAC_HTTP_HEADER_TIMEOUT_S)\n")


class GuardedHttp(HttpToolsProtocol):
    """uvicorn's HTTP protocol (httptools), with a deadline and a size limit for each
    request's headers, and a limit on the connections of one client address.
    :func:`guarded_http` makes the class a server uses, with its settings."""

    header_timeout_s = 10.0
    per_address = 256
    _open: dict[str, int] = {}
    """Connections open per client address (each class of :func:`guarded_http` has its own)."""

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        self._late: asyncio.TimerHandle | None = None
        self._counted: str | None = None
        self._header_bytes = 0
        super().connection_made(transport)
        address = self.client[0] if self.client else None
        if address is not None:
            n = self._open.get(address, 0)
            if n >= self.per_address:
                transport.write(TOO_MANY)
                transport.close()
                return
            self._open[address] = n + 1
            self._counted = address
        self._arm()

    def _arm(self) -> None:
        """Give the next request's headers ``header_timeout_s`` from now."""
        self._disarm()
        self._late = self.loop.call_later(self.header_timeout_s, self._too_slow)

    def _disarm(self) -> None:
        if self._late is not None:
            self._late.cancel()
            self._late = None

    def _too_slow(self) -> None:
        self._late = None
        if not self.transport.is_closing():
            self.transport.write(TOO_SLOW)
            self.transport.close()

    def _release(self) -> None:
        self._disarm()
        address, self._counted = self._counted, None
        if address is not None:
            n = self._open.get(address, 1) - 1
            if n > 0:
                self._open[address] = n
            else:
                self._open.pop(address, None)

    def on_message_begin(self) -> None:
        self._header_bytes = 0
        super().on_message_begin()

    def _count(self, n: int) -> None:
        self._header_bytes += n
        if self._header_bytes > MAX_HEADER_BYTES and not self.transport.is_closing():
            self._disarm()
            self.transport.write(TOO_BIG)
            self.transport.close()

    def on_url(self, url: bytes) -> None:
        self._count(len(url))
        super().on_url(url)

    def on_header(self, name: bytes, value: bytes) -> None:
        self._count(len(name) + len(value) + 4)
        super().on_header(name, value)

    def on_headers_complete(self) -> None:
        self._disarm()
        super().on_headers_complete()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        # waiting for the next request (uvicorn armed its keep-alive timer: no request is
        # pipelined behind this one, whose headers would be in already)
        if self.timeout_keep_alive_task is not None and not self.transport.is_closing():
            self._arm()

    def handle_websocket_upgrade(self) -> None:
        self._release()
        super().handle_websocket_upgrade()

    def connection_lost(self, exc: Exception | None) -> None:
        self._release()
        super().connection_lost(exc)


def guarded_http(header_timeout_s: float, per_address: int) -> type[GuardedHttp]:
    """The protocol class for ``uvicorn.run(http=...)`` with these limits."""
    attrs: dict[str, Any] = {"header_timeout_s": header_timeout_s,
                             "per_address": per_address, "_open": {}}
    return type("GuardedHttp", (GuardedHttp,), attrs)
