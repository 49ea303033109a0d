"""The cluster recipe: compose.yaml's services (server, Dask scheduler, two workers)
started from the image with the same commands and environment, on loopback: a sweep
posted to the server runs on the workers (the scheduler's task stream says which) and
equals a local sweep; a worker killed mid-sweep loses no point."""

from __future__ import annotations

import json
import subprocess
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
import yaml
from podmanlib import (
    KEY,
    ROOT,
    exec_json,
    figure,
    free_port,
    local_sweep_table,
    podman,
    remove,
    start,
    unique,
    wait_healthy,
)

GRID = {"fuel_energy": {"start": 30000, "stop": 60000, "count": 12},
        "P_b0": {"start": 250, "stop": 330, "count": 5}}
UNTIL_REAL = 5
CLI_GRID = ["--grid", "fuel_energy=30000:60000:12", "--grid", "P_b0=250:330:5",
            "--until-real", str(UNTIL_REAL)]
N_POINTS = 12 * 5

STREAM = (
    "import json, os; from distributed import Client\n"
    "c = Client(os.environ['BEAC_DASK_ADDRESS'], timeout=20)\n"
    "names = {a: w['name'] for a, w in c.scheduler_info()['workers'].items()}\n"
    "recs = c.run_on_scheduler(lambda dask_scheduler: [\n"
    "    (str(r['key']), r['worker'], max(s['stop'] for s in r['startstops']))\n"
    "    for r in dask_scheduler.get_task_stream()])\n"
    "print(json.dumps({'workers': names, 'tasks': recs}))\n")


WATCH = (
    "import json, sys, time, os; from distributed import Client\n"
    "c = Client(os.environ['BEAC_DASK_ADDRESS'], timeout=20)\n"
    "dead = set(sys.argv[1:])\n"
    "def held_by(dask_scheduler, dead):\n"
    "    return sorted(str(ts.key) for a in dead if a in dask_scheduler.workers\n"
    "                  for ts in dask_scheduler.workers[a].processing\n"
    "                  if str(ts.key).startswith('run_batch'))\n"
    "print('ready')\n"
    "end = time.monotonic() + 120\n"
    "while not (held := c.run_on_scheduler(held_by, dead=dead)):\n"
    "    if time.monotonic() > end: print('timeout'); sys.exit(1)\n"
    "    time.sleep(0.02)\n"
    "print(json.dumps(held))\n")


def _loopback(value: str, ports: dict[str, int]) -> str:
    """A compose value with the service names and ports made loopback ones."""
    value = value.replace("tcp://scheduler:8786", f"tcp://127.0.0.1:{ports['scheduler']}")
    return value


def _services() -> dict[str, Any]:
    return yaml.safe_load((ROOT / "compose.yaml").read_text())["services"]


@pytest.fixture(scope="module")
def cluster(image: str, volume: str) -> Iterator[dict[str, Any]]:
    """compose.yaml's four services, each a container on the host's network bound to
    127.0.0.1 (the recipe's own network and published port are the only changes)."""
    services = _services()
    assert set(services) == {"server", "scheduler", "worker-1", "worker-2"}
    ports = {"scheduler": free_port(), "server": free_port()}
    names: dict[str, str] = {}
    try:
        for svc in ("scheduler", "worker-1", "worker-2", "server"):
            spec = services[svc]
            assert spec["image"].startswith("${BEAC_IMAGE"), spec["image"]
            cmd = [_loopback(str(w), ports) for w in spec["command"]]
            if svc == "scheduler":
                cmd[cmd.index("--host") + 1] = "127.0.0.1"
                cmd[cmd.index("--port") + 1] = str(ports["scheduler"])
            elif svc.startswith("worker"):
                cmd += ["--host", "127.0.0.1"]
            env = {k: _loopback(str(v), ports) for k, v in (spec.get("environment") or {}).items()}
            args: list[str] = []
            if svc == "server":
                assert env.pop("BEAC_API_KEY").startswith("${BEAC_API_KEY")
                env.update(BEAC_API_KEY=KEY, BEAC_HOST="127.0.0.1",
                           BEAC_PORT=str(ports["server"]),
                           BEAC_ALLOWED_HOSTS=env["BEAC_ALLOWED_HOSTS"].replace(
                               "${BEAC_PUBLIC_HOST:-localhost}", "localhost"))
                assert spec["volumes"] == ["beac-jobs:/data"]
                args = ["-v", f"{volume}:/data"]
            names[svc] = start(unique(svc), *args, image, *cmd, env=env)
            if svc == "scheduler":
                time.sleep(2)
        base = f"127.0.0.1:{ports['server']}"
        wait_healthy(base, names["server"])
        for _ in range(120):
            info = exec_json(names["server"], STREAM)
            if sorted(info["workers"].values()) == ["worker-1", "worker-2"]:
                break
            time.sleep(1)
        else:
            raise AssertionError(f"the workers never joined the scheduler: {info}")
        yield {"base": base, "names": names}
    finally:
        remove(*names.values())


@pytest.fixture(scope="module")
def local_table(image: str) -> list[dict[str, Any]]:
    t0 = time.monotonic()
    table = local_sweep_table(["pescara", *CLI_GRID])
    figure(f"local sweep (one worker, fresh container): {len(table)} points in "
           f"{time.monotonic() - t0:.1f} s")
    return table


def _post_sweep(base: str) -> str:
    r = httpx.post(f"http://{base}/api/sweeps", headers={"X-API-Key": KEY},
                   json={"patch": "pescara", "until_real": UNTIL_REAL, "grid": GRID})
    assert r.status_code == 202, r.text
    return str(r.json()["id"])


def _sweep(base: str, jid: str, wait: float = 10) -> dict[str, Any]:
    r = httpx.get(f"http://{base}/api/sweeps/{jid}", params={"wait": wait},
                  headers={"X-API-Key": KEY}, timeout=wait + 20)
    assert r.status_code == 200, r.text
    return dict(r.json())


def _finish(base: str, jid: str) -> dict[str, Any]:
    for _ in range(90):
        job = _sweep(base, jid)
        if job["status"] in ("done", "failed", "cancelled"):
            return job
    raise AssertionError(f"sweep {jid} did not finish: {job['n_done']} done")


def _tasks_by_worker(name: str, before: int) -> dict[str, int]:
    info = exec_json(name, STREAM)
    counts: dict[str, int] = {}
    for key, addr, _stop in info["tasks"][before:]:
        if key.startswith("run_batch"):
            who = info["workers"].get(addr, addr)
            counts[who] = counts.get(who, 0) + 1
    return counts


def _stream_len(name: str) -> int:
    return len(exec_json(name, STREAM)["tasks"])


CONFIG = (
    "import json, os; from distributed import Client\n"
    "c = Client(os.environ['BEAC_DASK_ADDRESS'], timeout=20)\n"
    "def cfg(**_):\n"
    "    import dask\n"
    "    return [dask.config.get(k) for k in ('distributed.worker.profile.enabled',\n"
    "            'distributed.admin.tick.interval', 'distributed.admin.system-monitor.interval')]\n"
    "print(json.dumps({'workers': sorted(map(str, c.run(cfg).values())),\n"
    "                  'scheduler': c.run_on_scheduler(cfg)}))\n")


def test_the_dask_services_run_with_the_recipes_settings(cluster: dict[str, Any]) -> None:
    """compose.yaml's x-dask-env reaches the scheduler's and the workers' processes: no
    worker profiler, health checks every 1 s and 5 s (Dask's defaults: on, 20 and 500 ms)."""
    env = yaml.safe_load((ROOT / "compose.yaml").read_text())["x-dask-env"]
    assert env == {"DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False",
                   "DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL": "1s",
                   "DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__INTERVAL": "5s"}
    info = exec_json(cluster["names"]["server"], CONFIG)
    assert info["workers"] == [str([False, "1s", "5s"])] * 2, info
    assert info["scheduler"] == [False, "1s", "5s"], info


def test_sweep_runs_on_the_workers_and_equals_a_local_sweep(
        cluster: dict[str, Any], local_table: list[dict[str, Any]]) -> None:
    base, server = cluster["base"], cluster["names"]["server"]
    before = _stream_len(server)
    t0 = time.monotonic()
    job = _finish(base, _post_sweep(base))
    wall = time.monotonic() - t0
    assert job["status"] == "done" and job["n_done"] == N_POINTS and job["n_failed"] == 0
    by_worker = _tasks_by_worker(server, before)
    assert set(by_worker) == {"worker-1", "worker-2"}, by_worker
    assert sorted(job["table"], key=lambda r: r["idx"]) == local_table
    figure(f"cluster sweep: {N_POINTS} pescara points (until_real {UNTIL_REAL}) in "
           f"{wall:.1f} s; run_batch tasks per worker per the scheduler: "
           f"{json.dumps(by_worker)}")


def test_a_worker_killed_mid_sweep_loses_no_point(
        cluster: dict[str, Any], local_table: list[dict[str, Any]]) -> None:
    base, names = cluster["base"], cluster["names"]
    server = names["server"]
    before = _stream_len(server)
    dead = {a for a, n in exec_json(server, STREAM)["workers"].items() if n == "worker-2"}
    t0 = time.monotonic()
    # worker-2 is killed the moment the scheduler has given it a batch of this sweep, so it
    # dies holding points: a watcher inside the server's container polls the scheduler
    # every 20 ms (a podman exec per poll would take longer than a batch).  Killing it
    # after it had finished a batch raced the rest of the sweep, which on a fast machine
    # was done before the kill landed.
    with subprocess.Popen(
            ["podman", "exec", server, "python", "-u", "-c", WATCH, *dead],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) as watcher:
        assert watcher.stdout is not None
        try:
            ready = watcher.stdout.readline().strip()
            assert ready == "ready", ready
            jid = _post_sweep(base)
            seen = watcher.stdout.readline().strip()
            podman("kill", names["worker-2"])
            assert seen.startswith("["), seen
            held = set(json.loads(seen))
        finally:
            watcher.kill()                  # the streams are closed by the with block
    job = _sweep(base, jid, wait=0)
    killed = time.time()                # the scheduler's clock is this machine's
    killed_at = job["n_done"]
    assert job["status"] == "running" and killed_at < N_POINTS, job["status"]
    job = _finish(base, jid)
    wall = time.monotonic() - t0
    assert job["status"] == "done" and job["n_done"] == N_POINTS and job["n_failed"] == 0
    assert sorted(job["table"], key=lambda r: r["idx"]) == local_table
    info = exec_json(server, STREAM)
    assert sorted(info["workers"].values()) == ["worker-1"]
    mine = [t for t in info["tasks"][before:] if t[0].startswith("run_batch")]
    # a batch the killed worker held and had not finished was run again by the survivor,
    # after the kill; every batch it held was finished by one of them
    done_by = {key: addr for key, addr, _ in mine}
    assert held <= set(done_by), (held, mine)
    rerun = [key for key, addr, stop in mine
             if key in held and addr not in dead and stop > killed]
    assert rerun, (held, killed, mine)
    after = _tasks_by_worker(server, before)
    figure(f"killed worker: worker-2 killed holding {len(held)} batch(es), when {killed_at} "
           f"of {N_POINTS} points were stored; {len(rerun)} of them run again on worker-1; "
           f"the sweep finished in {wall:.1f} s in all, no point lost, table equal to the "
           f"local sweep; "
           f"run_batch tasks per worker: {json.dumps(after)}")
