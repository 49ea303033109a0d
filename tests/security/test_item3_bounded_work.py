"""Item 3: every request's work is bounded before it starts.  Huge bodies are refused
with 413 before they are read, absurd patches before they are compiled, a cancelled
job's running point stops, long polls leave /healthz alone, and a figure's ``t`` counts
against its cap."""

from __future__ import annotations

import asyncio
import contextlib
import select
import socket
import time
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import pytest
from secutil import Server, ServerPool, healthz_watch, rss_growth

pytestmark = pytest.mark.timeout(120)

BODY_BYTES = 300_000_000
RSS_SLACK_MB = 16.0
"""'A few MB': what refusing a huge request may cost the server."""
LONG_RUN = {"patch": "fig06_mass_spring", "until": 1e6, "sample_dt": 5, "rtol": 1e-12,
            "settings": {"P1": 0}}
"""Most of a minute of one worker: a million cycles of the 1 Hz oscillator, undamped
(P1 = 0; damped, its volts decay to nothing within an hour of computer time and the
engine's steps grow across the rest)."""
SHORT_RUN = {"patch": "fig06_mass_spring", "until": 1}


@pytest.fixture(scope="module")
def pool(store_env: Callable[..., dict[str, str]]) -> Iterator[ServerPool]:
    # one worker, so that a point left running blocks the next job; runs long enough to
    # hold it for minutes
    p = ServerPool(store_env(BEAC_WORKERS="1", BEAC_MAX_RUN_COMPUTER_S="1e7"))
    yield p
    p.close()


def _post_huge_body(srv: Server, chunked: bool) -> tuple[bytes, int]:
    """POST a 300 MB body to /api/runs; stop sending as soon as the server answers.
    Returns (the answer's first bytes, body bytes sent)."""
    ip, port = srv.base.rsplit(":", 1)
    head = ["POST /api/runs HTTP/1.1", f"Host: {srv.base}", "Content-Type: application/json",
            "Connection: close", "Expect: 100-continue"]
    head.append("Transfer-Encoding: chunked" if chunked else f"Content-Length: {BODY_BYTES}")
    chunk = b" " * (64 * 1024)
    frame = b"%x\r\n%s\r\n" % (len(chunk), chunk) if chunked else chunk
    sent = 0
    answer = b""
    with socket.create_connection((ip, int(port)), timeout=10) as sock:
        sock.sendall(("\r\n".join(head) + "\r\n\r\n").encode())
        # a server that refuses on the headers answers before asking for the body
        if select.select([sock], [], [], 1.0)[0]:
            answer = sock.recv(65536)
            if answer.startswith(b"HTTP/1.1 100"):
                answer = answer.split(b"\r\n\r\n", 1)[1]
        end = time.monotonic() + 30
        try:
            while not answer and sent < BODY_BYTES and time.monotonic() < end:
                if select.select([sock], [], [], 0)[0]:
                    answer = sock.recv(65536)
                    break
                sock.sendall(frame)
                sent += len(chunk)
            if not answer:
                if chunked:
                    sock.sendall(b"0\r\n\r\n")
                sock.settimeout(20)
                answer = sock.recv(65536)
        except (BrokenPipeError, ConnectionResetError):
            with contextlib.suppress(OSError):
                answer = answer or sock.recv(65536)
    return answer, sent


@pytest.mark.parametrize("chunked", [False, True], ids=["content-length", "chunked"])
def test_a_300_mb_body_is_refused_with_413(server: Server, chunked: bool) -> None:
    srv = server          # the shared one: what it keeps counts against the suite's bound
    with healthz_watch(srv):
        with rss_growth(srv) as rss:
            answer, sent = _post_huge_body(srv, chunked)
        status = answer.split(b"\r\n", 1)[0].decode(errors="replace")
        assert status.startswith("HTTP/1.1 413"), \
            f"after {sent / 1e6:.0f} MB sent: {status or 'no answer'}"
        before, peak = rss
        assert peak - before <= RSS_SLACK_MB, f"RSS {before:.0f} -> {peak:.0f} MB"


def test_400_includes_are_refused_quickly(pool: ServerPool) -> None:
    srv = pool.get()
    incs = "".join(f'[include.p{i}]\npatch = "pescara"\nprefix = "p{i}"\n\n' for i in range(400))
    text = '[patch]\ntitle = "many"\n\n' + incs
    assert len(text) < 20_000
    with healthz_watch(srv):
        try:
            r = httpx.post(f"{srv.http}/api/runs", json={"patch_text": text, "until": 1},
                           timeout=5)
        except httpx.TimeoutException:
            pool.recycle()
            pytest.fail("400 includes: no answer within 5 s")
        assert 400 <= r.status_code < 500, f"{r.status_code} {r.text[:300]}"


def test_render_counts_t_against_its_cap(server: Server) -> None:
    srv = server
    body = b'{"kind": "recorder", "t": [' + b"0," * 2_999_999 + b'0], "channels": ' \
        b'[{"name": "a", "volts": [0]}]}'
    with healthz_watch(srv):
        with rss_growth(srv) as rss:
            r = httpx.post(f"{srv.http}/api/render/svg", content=body, timeout=30,
                           headers={"Content-Type": "application/json"})
        assert 400 <= r.status_code < 500, f"{r.status_code} {r.text[:300]}"
        before, peak = rss
        assert peak - before <= RSS_SLACK_MB, f"RSS {before:.0f} -> {peak:.0f} MB"


def _submit(srv: Server, body: dict[str, Any]) -> str:
    r = httpx.post(f"{srv.http}/api/runs", json=body, timeout=15)
    assert r.status_code == 202, r.text[:300]
    return str(r.json()["id"])


def _wait_running(srv: Server, jid: str, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        st = httpx.get(f"{srv.http}/api/runs/{jid}", timeout=10).json()["status"]
        if st == "running":
            return
        assert st in ("queued", "running"), f"the long run ended: {st}"
        time.sleep(0.2)
    raise AssertionError(f"the long run did not start within {timeout} s")


def test_a_long_runs_report_leaves_healthz_alone(pool: ServerPool) -> None:
    srv = pool.get()
    jid = _submit(srv, {"patch": "pescara", "until": 2_000, "sample_dt": 0.1})
    st = httpx.get(f"{srv.http}/api/runs/{jid}?wait=60", timeout=70).json()["status"]
    assert st == "done", st
    with healthz_watch(srv):
        with rss_growth(srv) as rss:
            r = httpx.get(f"{srv.http}/api/runs/{jid}/report.html", timeout=90)
        assert r.status_code < 500, f"{r.status_code} {r.text[:300]}"
        before, peak = rss
        assert peak - before <= 50, f"RSS {before:.0f} -> {peak:.0f} MB"


def test_60_long_polls_leave_healthz_alone(pool: ServerPool) -> None:
    srv = pool.get()
    jid = _submit(srv, LONG_RUN)

    async def polls() -> list[int]:
        limits = httpx.Limits(max_connections=80)
        async with httpx.AsyncClient(limits=limits, timeout=30) as client:
            rs = await asyncio.gather(*(client.get(f"{srv.http}/api/runs/{jid}?wait=15")
                                        for _ in range(60)), return_exceptions=True)
        return [r.status_code if isinstance(r, httpx.Response) else 0 for r in rs]

    try:
        with healthz_watch(srv):
            codes = asyncio.run(polls())
        assert codes.count(200) == 60, f"long polls answered {sorted(set(codes))}"
    finally:
        httpx.delete(f"{srv.http}/api/runs/{jid}", timeout=10)


def _burst(srv: Server, method: str, path: str, bodies: list[Any] | None, n: int = 200
           ) -> list[int]:
    async def go() -> list[int]:
        limits = httpx.Limits(max_connections=n)
        async with httpx.AsyncClient(limits=limits, timeout=60) as client:
            rs = await asyncio.gather(*(client.request(method, f"{srv.http}{path}",
                                                       json=None if bodies is None else b)
                                        for b in (bodies or [None] * n)),
                                      return_exceptions=True)
        return [r.status_code if isinstance(r, httpx.Response) else 0 for r in rs]
    return asyncio.run(go())


def test_a_class_opening_one_patch_leaves_healthz_alone(pool: ServerPool) -> None:
    """200 consoles asking for pescara's description at once: it is compiled once, not
    200 times (about 30 ms each, 6 s of the server's core)."""
    srv = pool.get()
    with healthz_watch(srv):
        codes = _burst(srv, "GET", "/api/patches/pescara", None)
    assert codes.count(200) == 200, f"answered {sorted(set(codes))}"


def test_200_sessions_and_200_runs_at_once_leave_healthz_alone(pool: ServerPool) -> None:
    """Past the caps (sessions per address, unfinished jobs) a request is refused before
    its machine is built or its patch validated: the refusals cost next to nothing."""
    srv = pool.get()
    with healthz_watch(srv):
        codes = _burst(srv, "POST", "/api/sessions", [{"patch": "pescara"}] * 200)
    assert codes.count(201) >= 1 and set(codes) <= {201, 429, 503}, sorted(set(codes))
    runs = [{"patch": "pescara", "until": 1, "settings": {"fuel_energy": f"{40000 + i} ft*lbf"}}
            for i in range(200)]
    with healthz_watch(srv):
        codes = _burst(srv, "POST", "/api/runs", runs)
    assert codes.count(202) >= 1 and set(codes) <= {202, 429}, sorted(set(codes))


def test_cancel_stops_a_running_point(pool: ServerPool) -> None:
    srv = pool.get()
    jid = _submit(srv, LONG_RUN)
    _wait_running(srv, jid)
    time.sleep(1.0)
    with healthz_watch(srv):
        r = httpx.delete(f"{srv.http}/api/runs/{jid}", timeout=10)
        assert r.status_code == 200 and r.json()["status"] == "cancelled", r.text[:300]
        # the one worker is free again: a short run finishes promptly
        short = _submit(srv, SHORT_RUN)
        st = httpx.get(f"{srv.http}/api/runs/{short}?wait=15", timeout=30).json()["status"]
    if st != "done":
        pool.recycle()
    assert st == "done", f"a 1 s run 15 s after the cancel is {st}: the point still runs"


def _chained_summers(n: int) -> str:
    els = [f'[elements.I0]\ntype = "integrator"\ninputs = [{{ from = "S{n - 1}" }}]\n'
           'ic = 0\n',
           '[elements.S0]\ntype = "summer"\ninputs = [{ from = "I0" }]\n']
    els += [f'[elements.S{i}]\ntype = "summer"\ninputs = [{{ from = "S{i - 1}" }}]\n'
            for i in range(1, n)]
    return '[patch]\ntitle = "chain"\n\n' + "\n".join(els)


def test_a_4000_element_patch_is_compiled_or_refused_quickly(pool: ServerPool) -> None:
    srv = pool.get()
    text = _chained_summers(4000)
    assert len(text) < 400_000
    with healthz_watch(srv):
        with rss_growth(srv) as rss:
            try:
                r = httpx.post(f"{srv.http}/api/runs", json={"patch_text": text, "until": 1},
                               timeout=10)
            except httpx.TimeoutException:
                pool.recycle()
                pytest.fail("4000 chained summers: no answer within 10 s")
        assert r.status_code < 500, f"{r.status_code} {r.text[:300]}"
        before, peak = rss
        assert peak - before <= 100, f"RSS {before:.0f} -> {peak:.0f} MB"


def test_distinct_big_quantities_do_not_fill_a_cache(server: Server) -> None:
    """Each distinct quantity string once kept its huge integer in pint's parse cache."""
    srv = server          # the shared one: what it keeps counts against the suite's bound
    with healthz_watch(srv):
        with rss_growth(srv) as rss:
            codes = set()
            for i in range(100):
                body = {"patch": "fig06_mass_spring", "until": 1,
                        "settings": {"m": f"{3 + i % 5}**{400_000 + i} slug"}}
                r = httpx.post(f"{srv.http}/api/runs", json=body, timeout=10)
                codes.add(r.status_code)
        before, peak = rss
        # 100 refusals may cost a few MB, not a huge integer each (about 0.15 MB here)
        assert peak - before <= 8, f"RSS {before:.0f} -> {peak:.0f} MB"
        assert codes <= set(range(400, 500)), f"answers {sorted(codes)}"
