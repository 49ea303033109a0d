"""A task of a sweep timed inside the worker that runs it, for ``bench/sweep_tasks.py``.

The bench's executors hand their workers :func:`timed_batch` instead of
``beac.jobs.points.run_batch``; it runs the task as that does and appends one line to the
file named by ``BEAC_TASK_LOG`` (which the workers inherit): the worker's process id, the
task's start and end (wall clock, seconds since the epoch), the CPU seconds of the
worker's process meanwhile, the task's points, and the CPU seconds of the thread that
ran the task (the rest of the process's are its other threads': a Dask worker's event
loop, its heartbeats).  A line is one short write to a file
opened for appending, so the workers' lines do not mix.
"""

from __future__ import annotations

import os
import time
from typing import Any

from beac.jobs.points import run_batch


def timed_batch(task: dict[str, Any]) -> list[tuple[int, str, dict[str, Any]]]:
    t0, c0, d0 = time.time(), time.process_time(), time.thread_time()
    out = run_batch(task)
    t1, c1, d1 = time.time(), time.process_time(), time.thread_time()
    with open(os.environ["BEAC_TASK_LOG"], "a", encoding="utf-8") as f:
        f.write(f"{os.getpid()} {t0!r} {t1!r} {c1 - c0!r} {len(task['points'])} "
                f"{d1 - d0!r}\n")
    return out
