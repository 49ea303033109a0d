"""Helpers shared by the benchmarks: timing and the RESULT line."""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable
from typing import Any


def best_of(fn: Callable[[], Any], repeat: int = 3) -> tuple[float, Any]:
    """Best wall time of ``repeat`` calls (and the last result)."""
    best = float("inf")
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def machine() -> str:
    """The processor and the cores this process may use, as the RESULT line names them: a
    ratio of compiled code to Python differs between processors (pescara's speedup over
    solve_ivp read 170 on one machine of two cores and 115 on another, whose compiled
    kernel ran 1.5 times faster and solve_ivp 2.3 times)."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            model = next((ln.split(":", 1)[1].strip() for ln in f
                          if ln.startswith("model name")), model)
    except OSError:
        pass
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    return f"{model}, {cores} cores"


def result(**figures: Any) -> None:
    """Print the RESULT line: the figures, and the machine they were measured on."""
    print("RESULT " + json.dumps({**figures, "machine": machine()}, sort_keys=True))
