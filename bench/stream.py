"""One controller and 30 viewers on loopback against a real ``beac serve``.

``pescara`` at the real machine's pace for 30 s: frames per second per
viewer, knob-to-first-affected-sample latency (the controller turns a pot
every second and times the first frame that holds samples from the ack's
``applies_from`` on), the server's CPU seconds and RSS.  The baseline is the
same session with the controller alone, measured the same way in the same
run, so ``cpu_ratio`` is what 30 extra viewers cost.

    python bench/stream.py [--viewers 30] [--seconds 30]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import websockets

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import result  # noqa: E402
from beac.api.local import running_server  # noqa: E402
from beac.api.stream import decode_samples  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def rss_mb(pid: int, key: str = "VmRSS") -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024
    return float("nan")


async def viewer(url: str, stop: float, counts: list[int], i: int) -> None:
    async with websockets.connect(url, max_size=None) as ws:
        while time.monotonic() < stop:
            try:
                msg = await asyncio.wait_for(ws.recv(), 1.0)
            except TimeoutError:
                continue
            if isinstance(msg, bytes):
                counts[i] += 1


async def controller(url: str, stop: float, lat: list[float], frames: list[int]) -> None:
    async with websockets.connect(url, max_size=None) as ws:
        await ws.recv()
        await ws.send(json.dumps({"type": "speed", "id": 0, "speed": "real"}))
        await ws.send(json.dumps({"type": "mode", "id": 1, "mode": "OPERATE"}))
        pending: dict[int, float] = {}
        waiting: list[tuple[float, float]] = []    # (applies_from, sent)
        next_turn = time.monotonic() + 2.0
        k = 10
        while time.monotonic() < stop:
            now = time.monotonic()
            if now >= next_turn:
                k += 1
                pending[k] = now
                await ws.send(json.dumps({"type": "set", "id": k,
                                          "values": {"P14.4": 0.03 + 0.001 * (k % 2)}}))
                next_turn = now + 1.0
            try:
                msg = await asyncio.wait_for(ws.recv(), 0.2)
            except TimeoutError:
                continue
            if isinstance(msg, bytes):
                frames[0] += 1
                meta, data = decode_samples(msg)
                t_last = meta["t0"] + meta["dt"] * (len(data) - 1)
                for item in list(waiting):
                    if t_last >= item[0]:
                        lat.append(time.monotonic() - item[1])
                        waiting.remove(item)
            else:
                m = json.loads(msg)
                if m.get("type") == "ack" and m.get("id") in pending:
                    waiting.append((m["applies_from"], pending.pop(m["id"])))


async def phase(base: str, viewers: int, seconds: float, pid: int) -> dict[str, float]:
    s = httpx.post(f"http://{base}/api/sessions", json={"patch": "pescara"}).json()
    ctl = f"ws://{base}/ws/sessions/{s['id']}?token={s['token']}"
    view = f"ws://{base}/ws/sessions/{s['id']}"
    counts = [0] * viewers
    lat: list[float] = []
    frames = [0]
    warm = time.monotonic() + 3.0
    stop = warm + seconds
    tasks = [asyncio.create_task(controller(ctl, stop, lat, frames))]
    tasks += [asyncio.create_task(viewer(view, stop, counts, i)) for i in range(viewers)]
    await asyncio.sleep(max(0.0, warm - time.monotonic()))
    c0 = cpu_seconds(pid)
    r0 = rss_mb(pid)
    n0 = list(counts)
    f0 = frames[0]
    await asyncio.gather(*tasks)
    c1 = cpu_seconds(pid)
    r1 = rss_mb(pid)
    httpx.delete(f"http://{base}/api/sessions/{s['id']}")
    fps = [(c - b) / seconds for c, b in zip(counts, n0, strict=True)]
    return {"cpu_s": c1 - c0, "rss_start_mb": r0, "rss_end_mb": r1,
            "viewer_fps_min": min(fps) if fps else float("nan"),
            "viewer_fps_mean": float(np.mean(fps)) if fps else float("nan"),
            "controller_fps": (frames[0] - f0) / seconds,
            "latency_p50_ms": 1e3 * float(np.percentile(lat, 50)) if lat else float("nan"),
            "latency_p95_ms": 1e3 * float(np.percentile(lat, 95)) if lat else float("nan")}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--viewers", type=int, default=30)
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args()
    with running_server() as (base, proc):
        alone = asyncio.run(phase(base, 0, args.seconds, proc.pid))
        crowd = asyncio.run(phase(base, args.viewers, args.seconds, proc.pid))
        peak = rss_mb(proc.pid, "VmHWM")
    print(f"{'':<22} {'controller alone':>17} {f'+ {args.viewers} viewers':>14}")
    for key in ("cpu_s", "controller_fps", "viewer_fps_min", "viewer_fps_mean",
                "latency_p50_ms", "latency_p95_ms", "rss_start_mb", "rss_end_mb"):
        print(f"{key:<22} {alone[key]:>17.2f} {crowd[key]:>14.2f}")
    print(f"server peak RSS {peak:.1f} MB; {args.seconds:g} s at the real machine's pace "
          f"(speed = alpha_t)")
    result(viewer_fps_min=crowd["viewer_fps_min"], latency_p50_ms=crowd["latency_p50_ms"],
           latency_p95_ms=crowd["latency_p95_ms"], cpu_ratio=crowd["cpu_s"] / alone["cpu_s"],
           cpu_alone_s=alone["cpu_s"], cpu_crowd_s=crowd["cpu_s"],
           rss_growth_mb=crowd["rss_end_mb"] - crowd["rss_start_mb"], peak_rss_mb=peak,
           viewers=args.viewers, seconds=args.seconds)


if __name__ == "__main__":
    main()
