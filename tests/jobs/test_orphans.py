"""A server killed outright (``kill -9``) takes its pools' workers with it.

A server shut down in order closes its pools.  One that is killed cannot: its workers
would finish the task in hand for no one, then wait for work forever, holding the job
store open beside the restarted server's own workers.  Each worker watches its parent
(:func:`beac.jobs.executor.exit_with_parent`) and ends within ``PARENT_POLL_S``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from beac.jobs.executor import PARENT_POLL_S

SERVER = """
import json, sys
from beac.jobs.executor import LocalExecutor
from beac.jobs.renders import RenderPool
ex = LocalExecutor(2)
assert ex.ready()                                 # the workers are up
renders = RenderPool(1)
renders._executor().submit(abs, 1).result()
pids = list(ex._pool._processes) + list(renders._executor()._processes)
print(json.dumps(pids), flush=True)
ex.submit({"patch": "pescara", "until": 1e5, "points": [(0, {})]})   # a long point
sys.stdin.read()
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_pool_workers_end_when_their_server_is_killed(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    pids: list[int] = []
    with subprocess.Popen([sys.executable, "-c", SERVER], stdin=subprocess.PIPE,
                          stdout=subprocess.PIPE, env=env, cwd=tmp_path, text=True) as proc:
        try:
            assert proc.stdout is not None
            pids = json.loads(proc.stdout.readline())
            assert len(pids) == 3 and all(_alive(p) for p in pids)
            time.sleep(0.5)                            # the long point has begun
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
            end = time.monotonic() + 10 * PARENT_POLL_S
            while any(_alive(p) for p in pids) and time.monotonic() < end:
                time.sleep(0.1)
            left = [p for p in pids if _alive(p)]
            assert not left, f"workers {left} outlived their killed server"
        finally:
            proc.kill()
            for p in pids:
                if _alive(p):
                    os.kill(p, signal.SIGKILL)
