"""Helpers of the image tests: podman, containers, ports, and the measured figures.

The tests are run by ``.ci/image.sh`` once it has built an image.

They start containers with podman and so need the image named by ``BEAC_TEST_IMAGE``
and podman's configuration that the script sets up; ``make test`` does not collect them
(it builds no image).  Every container joins the host's network and binds loopback
only, so no test traffic leaves 127.0.0.1.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

IMAGE = os.environ.get("BEAC_TEST_IMAGE", "")
ROOT = Path(__file__).resolve().parents[2]
KEY = "deploy-test-key-" + uuid.uuid4().hex

FIGURES: list[str] = []
"""Measured figures, printed at the end of the run (the tests assert behaviour)."""


def figure(line: str) -> None:
    FIGURES.append(line)


def podman(*args: str, check: bool = True, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run podman; a failure shows its stderr."""
    out = subprocess.run(["podman", *args], capture_output=True, text=True, timeout=timeout)
    if check and out.returncode != 0:
        raise AssertionError(f"podman {' '.join(args[:3])} failed ({out.returncode}): "
                             f"{out.stderr[-3000:]}")
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def unique(name: str) -> str:
    return f"beac-test-{name}-{uuid.uuid4().hex[:8]}"


def start(name: str, *args: str, env: dict[str, str] | None = None,
          network: str = "host") -> str:
    """Start a detached container of the image; its name is returned."""
    flags = ["run", "-d", "--name", name, "--network", network]
    for k, v in (env or {}).items():
        flags += ["-e", f"{k}={v}"]
    podman(*flags, *args)
    return name


def remove(*names: str) -> None:
    for n in names:
        podman("rm", "-f", "-t", "2", n, check=False)


def logs(name: str) -> str:
    out = podman("logs", name, check=False)
    return out.stdout + out.stderr


def wait_healthy(base: str, name: str, timeout: float = 120) -> None:
    """Poll /healthz until it answers; a container that exits shows its log."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if httpx.get(f"http://{base}/healthz", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        state = podman("inspect", "--format", "{{.State.Running}}", name, check=False)
        if state.stdout.strip() == "false":
            raise AssertionError(f"container {name} exited:\n{logs(name)[-3000:]}")
        time.sleep(0.5)
    raise AssertionError(f"{base}/healthz never answered:\n{logs(name)[-3000:]}")


def exec_json(name: str, code: str, timeout: float = 300) -> Any:
    """Run Python inside a running container and parse the JSON it prints last."""
    out = podman("exec", name, "python", "-c", code, timeout=timeout)
    return json.loads(out.stdout.strip().splitlines()[-1])


def local_sweep_table(args: list[str]) -> list[dict[str, Any]]:
    """The table of a sweep run by ``beac sweep`` on local workers in a fresh container
    (no network), for comparing with the same sweep run elsewhere."""
    out = podman("run", "--rm", "--network", "none", IMAGE, "beac", "sweep", *args,
                 "--workers", "1", "--json", timeout=900)
    return sorted(json.loads(out.stdout)["table"], key=lambda r: r["idx"])


@pytest.fixture(scope="session")
def image() -> str:
    assert podman("image", "exists", IMAGE, check=False).returncode == 0, \
        f"no image {IMAGE}: .ci/image.sh builds it"
    return IMAGE


@pytest.fixture(scope="session")
def volume() -> Iterator[str]:
    name = unique("jobs")
    podman("volume", "create", name)
    yield name
    podman("volume", "rm", "-f", name, check=False)
