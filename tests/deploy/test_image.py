"""Smoke test of the built image: a container serves the console and the job endpoints,
streams samples, renders figures with its own Chromium, keeps its job store across a
restart, and runs the kernel that was compiled into it instead of compiling again."""

from __future__ import annotations

import asyncio
import hashlib
import json
import re
import struct
import time
from collections.abc import Iterator

import httpx
import pytest
import websockets
from podmanlib import (
    IMAGE,
    KEY,
    ROOT,
    exec_json,
    figure,
    free_port,
    logs,
    podman,
    remove,
    start,
    unique,
    wait_healthy,
)

CACHE = "/app/server/beac/engine/__pycache__"


@pytest.fixture(scope="module")
def server(image: str, volume: str) -> Iterator[tuple[str, str]]:
    """One container on a port other than 8000, with the admin key and the store volume."""
    port = free_port()
    name = unique("server")
    t0 = time.monotonic()
    start(name, "-v", f"{volume}:/data", image,
          env={"BEAC_HOST": "127.0.0.1", "BEAC_PORT": str(port), "BEAC_API_KEY": KEY})
    base = f"127.0.0.1:{port}"
    try:
        wait_healthy(base, name)
        figure(f"server container answered /healthz {time.monotonic() - t0:.1f} s after "
               "podman run")
        yield base, name
    finally:
        remove(name)


def _cache_listing(name: str) -> str:
    return podman("exec", name, "sh", "-c", f"ls -l --time-style=+%s {CACHE}").stdout


def test_first_run_in_a_fresh_container_loads_the_build_time_kernel(image: str) -> None:
    """The kernel's cache files are the image's and stay untouched by the first run,
    numba reports cache hits and no misses, and the CLI prints no compile notice."""
    name = unique("first-run")
    start(name, image, "sleep", "600", network="none")
    try:
        before = _cache_listing(name)
        assert "kernel.advance-" in before and ".nbi" in before, before
        t0 = time.monotonic()
        run = podman("exec", name, "beac", "run", "fig06_mass_spring", "--json")
        first_s = time.monotonic() - t0
        assert "compiling" not in run.stderr, run.stderr
        assert json.loads(run.stdout)["patch"] == "fig06_mass_spring"
        assert _cache_listing(name) == before       # nothing compiled, nothing written
        stats = exec_json(name, (
            "import json; from beac.analysis.runs import run_patch; "
            "from beac.engine import kernel; run_patch('pescara', until=20); "
            "print(json.dumps({'hits': sum(kernel.advance.stats.cache_hits.values()), "
            "'misses': sum(kernel.advance.stats.cache_misses.values())}))"))
        assert stats["hits"] >= 1 and stats["misses"] == 0, stats
        figure(f"first `beac run fig06_mass_spring` in a fresh container: {first_s:.2f} s "
               "(podman exec included; kernel loaded from the image's cache)")
    finally:
        remove(name)


def test_health_and_patches(server: tuple[str, str]) -> None:
    base, _ = server
    assert httpx.get(f"http://{base}/healthz").status_code == 200
    listed = {p["id"] for p in httpx.get(f"http://{base}/api/patches").json()}
    assert listed == {p.stem for p in (ROOT / "patches").glob("*.toml")}


def test_the_console_page_and_every_asset_it_loads_are_served(server: tuple[str, str]) -> None:
    """The page's scripts and styles (plotly.js and elkjs among them) come from the image,
    elkjs byte for byte the file npm installs from package-lock.json, and the patch board's
    wiring is there for a patch with includes."""
    base, _ = server
    page = httpx.get(f"http://{base}/")
    assert page.status_code == 200
    assets = re.findall(r'(?:src|href)="(/?[^"#:]+\.(?:js|css))"', page.text)
    assert "/vendor/elk.bundled.js" in assets and "/vendor/plotly.min.js" in assets
    for a in assets:
        r = httpx.get(f"http://{base}/{a.lstrip('/')}")
        assert r.status_code == 200 and len(r.content) > 100, a
    elk = httpx.get(f"http://{base}/vendor/elk.bundled.js").content
    local = ROOT / "node_modules" / "elkjs" / "lib" / "elk.bundled.js"
    assert local.exists(), "run 'make test' (npm ci) first: the file npm installs is the reference"
    assert hashlib.sha256(elk).hexdigest() == hashlib.sha256(local.read_bytes()).hexdigest()
    board = httpx.get(f"http://{base}/api/board/pescara").json()
    assert board["elements"] and board["wires"]


def test_healthcheck_follows_beac_port(server: tuple[str, str]) -> None:
    """The image's HEALTHCHECK passes on this container's port (not 8000) and fails when
    BEAC_PORT names a port where nothing listens."""
    _, name = server
    assert podman("healthcheck", "run", name, check=False).returncode == 0
    test = json.loads(podman("image", "inspect", "--format",
                             "{{json .Config.Healthcheck.Test}}", IMAGE).stdout)
    assert test[0] == "CMD"
    wrong = podman("exec", "-e", f"BEAC_PORT={free_port()}", name, *test[1:], check=False)
    assert wrong.returncode != 0


async def _first_frame(base: str) -> tuple[float, bytes]:
    s = httpx.post(f"http://{base}/api/sessions", json={"patch": "pescara"}).json()
    async with websockets.connect(f"ws://{base}/ws/sessions/{s['id']}?token={s['token']}",
                                  max_size=None) as ws:
        hello = json.loads(await ws.recv())
        assert hello["type"] == "hello" and hello["role"] == "controller"
        await ws.send(json.dumps({"type": "mode", "id": 1, "mode": "OPERATE"}))
        t0 = time.monotonic()
        while True:
            # the bound: frames within 5 s of OPERATE (a compile takes 15 s or more)
            msg = await asyncio.wait_for(ws.recv(), timeout=5 - (time.monotonic() - t0))
            if isinstance(msg, bytes):
                return time.monotonic() - t0, msg


def test_websocket_streams_samples_after_operate(server: tuple[str, str]) -> None:
    base, _ = server
    delay, frame = asyncio.run(_first_frame(base))
    magic, version, kind = struct.unpack_from("<4sBB", frame)
    n, c = struct.unpack_from("<II", frame, 12)
    assert (magic, version, kind) == (b"BEAC", 1, 1)
    assert n >= 1 and c >= 1 and len(frame) >= 36 + 4 * n * c   # events may follow
    figure(f"first websocket sample frame of the container's first session: {delay:.2f} s "
           "after OPERATE")


def _wait_done(base: str, path: str, headers: dict[str, str]) -> dict:
    for _ in range(60):
        job = httpx.get(f"http://{base}{path}?wait=10", headers=headers, timeout=30).json()
        if job["status"] in ("done", "failed", "cancelled"):
            return job
    raise AssertionError(f"{path} did not finish: {job}")


@pytest.fixture(scope="module")
def run_job(server: tuple[str, str]) -> dict:
    base, _ = server
    r = httpx.post(f"http://{base}/api/runs", headers={"X-API-Key": KEY},
                   json={"patch": "fig06_mass_spring", "until": 2})
    assert r.status_code == 202, r.text
    return _wait_done(base, f"/api/runs/{r.json()['id']}", {"X-API-Key": KEY})


def test_job_endpoints_need_the_key(server: tuple[str, str], run_job: dict) -> None:
    base, _ = server
    body = {"patch": "fig06_mass_spring", "until": 2}
    assert httpx.post(f"http://{base}/api/runs", json=body).status_code == 401
    wrong = httpx.post(f"http://{base}/api/runs", json=body,
                       headers={"X-API-Key": "not-the-key-0123456789"})
    assert wrong.status_code in (401, 403)
    assert run_job["status"] == "done" and run_job["n_done"] == 1


def test_job_result_equals_the_cli_run(image: str, run_job: dict) -> None:
    """The server's run and `beac run` in another fresh container agree exactly."""
    cli = json.loads(podman("run", "--rm", "--network", "none", image, "beac", "run",
                            "fig06_mass_spring", "--until", "2", "--json").stdout)
    res = run_job["result"]
    assert res["until_computer_s"] == cli["until_computer_s"] == 2
    assert res["final"] == cli["final"]


def test_plot_png_is_rendered_by_the_images_chromium(server: tuple[str, str],
                                                     run_job: dict) -> None:
    base, _ = server
    r = httpx.get(f"http://{base}/api/runs/{run_job['id']}/plots/recorder.png",
                  headers={"X-API-Key": KEY}, timeout=120)
    assert r.status_code == 200, r.text[:500]
    png = r.content
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and png[12:16] == b"IHDR"
    width, height = struct.unpack(">II", png[16:24])
    assert width >= 300 and height >= 200 and len(png) > 10_000


def test_a_report_draws_the_patch_board_with_the_images_chromium_and_elkjs(
        server: tuple[str, str], run_job: dict) -> None:
    """The report's patch board figure is laid out by the image's elkjs and drawn by its
    Chromium: every element of Fig. 6 (A1, A2, A3) on it, and its pots' settings."""
    base, _ = server
    r = httpx.get(f"http://{base}/api/runs/{run_job['id']}/report.html",
                  headers={"X-API-Key": KEY}, timeout=180)
    assert r.status_code == 200, r.text[:500]
    boards = re.findall(r'<svg id="board-fig-\d+".*?</svg>', r.text, re.S)
    assert boards, "no patch board figure in the image's report"
    drawn = set(re.findall(r'data-element="([^"]+)"', boards[0]))
    assert drawn == {"A1", "A2", "A3"}
    assert "0.400" in boards[0]                     # P1, the patch's damping setting


def test_job_store_survives_a_restart(server: tuple[str, str], run_job: dict) -> None:
    base, name = server
    podman("restart", "-t", "5", name)
    wait_healthy(base, name)
    again = httpx.get(f"http://{base}/api/runs/{run_job['id']}",
                      headers={"X-API-Key": KEY}).json()
    assert again["status"] == "done" and again["result"] == run_job["result"]


def test_job_endpoints_stay_off_beyond_loopback_without_a_key(image: str) -> None:
    """Bound to 0.0.0.0 with no key (in a container with no network but its own
    loopback), the console answers and the job endpoints refuse with the reason."""
    name = unique("nokey")
    start(name, image, network="none")
    try:
        code = (
            "import json, time, urllib.request, urllib.error\n"
            "def call(method, path, body=None):\n"
            "    req = urllib.request.Request('http://127.0.0.1:8000' + path, method=method,\n"
            "        data=None if body is None else json.dumps(body).encode(),\n"
            "        headers={'Content-Type': 'application/json'})\n"
            "    try:\n"
            "        with urllib.request.urlopen(req, timeout=5) as r:\n"
            "            return r.status, r.read().decode()\n"
            "    except urllib.error.HTTPError as e:\n"
            "        return e.code, e.read().decode()\n"
            "for _ in range(240):\n"
            "    try:\n"
            "        health = call('GET', '/healthz'); break\n"
            "    except OSError:\n"
            "        time.sleep(0.5)\n"
            "run = call('POST', '/api/runs', {'patch': 'fig06_mass_spring', 'until': 1})\n"
            "print(json.dumps({'health': health[0], 'run': run}))\n")
        got = exec_json(name, code)
        assert got["health"] == 200
        status, text = got["run"]
        assert status == 403 and "job endpoints are off" in text, got
        # and the server said so once, at start-up
        assert logs(name).count("the job endpoints (/api/runs, /api/sweeps) are off") == 1
    finally:
        print(logs(name)[-2000:])
        remove(name)
