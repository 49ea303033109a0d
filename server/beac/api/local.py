"""A ``beac serve`` subprocess on a free loopback port (tests, benchmarks, notebooks)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def running_server(env: dict[str, str] | None = None,
                   timeout_s: float = 120.0) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """Yield ``("127.0.0.1:PORT", process)`` once ``/healthz`` answers and says the
    engine's warm-up is over (so that what the caller measures is not the start); stop
    it after."""
    port = free_port()
    # its own process group: stopping it stops its job workers too
    proc = subprocess.Popen([sys.executable, "-m", "beac.cli", "serve", "--port", str(port)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, **(env or {})}, start_new_session=True)
    base = f"127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + timeout_s
        answered = False
        while True:
            try:
                r = httpx.get(f"http://{base}/healthz", timeout=0.5)
                answered = r.status_code == 200
                if answered and r.json().get("engine") != "warming":
                    break
            except httpx.HTTPError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(
                    f"beac serve on {base} answers, but its engine did not warm up within "
                    f"{timeout_s:g} s" if answered and proc.poll() is None
                    else f"beac serve did not start on {base}")
            time.sleep(0.1)
        yield base, proc
    finally:
        stop_group(proc)


def stop_group(proc: subprocess.Popen[bytes], sig: int = signal.SIGTERM) -> None:
    """Signal the server's whole process group and wait for the server to exit."""
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        return
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
