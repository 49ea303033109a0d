"""Where a report costs memory: the server process, before and after the render pool.

A long run (pescara, 20,000 s of computer time sampled every 0.1 s: the largest a
default server accepts) is stored as a job; then its report.html is asked for ten
times, either as the routes did it before (computed in this process, with their
cache of four runs) or through ``JobService.run_report`` (computed in a render
worker).  The figures are this process's resident memory before and after, its
peak, and the seconds per request.  Usage: ``python bench/renders.py [inprocess|worker]``
(each mode in its own process, so one does not inherit the other's memory).
"""

from __future__ import annotations

import asyncio
import os
import sys
import tempfile
import time
from collections import OrderedDict
from typing import Any

sys.path.insert(0, os.path.dirname(__file__))
from _common import result  # noqa: E402
from beac.jobs.service import JobService  # noqa: E402
from beac.jobs.spec import Limits, RunJobRequest  # noqa: E402
from beac.jobs.store import FINAL  # noqa: E402

REQUESTS = 10
LONG = {"patch": "pescara", "until": 20000.0, "sample_dt": 0.1}


def rss_mb() -> tuple[float, float]:
    """(resident, peak resident) of this process in MB."""
    fields = {}
    with open("/proc/self/status") as f:
        for line in f:
            k, _, v = line.partition(":")
            fields[k] = v
    return int(fields["VmRSS"].split()[0]) / 1024, int(fields["VmHWM"].split()[0]) / 1024


def in_process(job: dict[str, Any]) -> bytes:
    """What the report route did before: recompute (cached) and build here."""
    from beac.analysis.runs import run_patch
    from beac.report import document

    cache = _CACHE
    if job["id"] not in cache:
        req = job["request"]
        cache[job["id"]] = run_patch(req["patch"], dict(req.get("settings", {})),
                                     until=req["until_computer_s"],
                                     sample_dt=req.get("sample_dt"), rtol=req.get("rtol"))
        while len(cache) > 4:
            cache.popitem(last=False)
    return document.to_html(document.build(cache[job["id"]])).encode()


_CACHE: OrderedDict[str, Any] = OrderedDict()


def main() -> None:
    mode = sys.argv[1] if len(sys.argv) > 1 else "worker"
    with tempfile.TemporaryDirectory(prefix="beac-bench-") as d:
        svc = JobService(d, Limits(10, 1e6, 10**9), workers=1)
        try:
            job, _ = svc.submit(RunJobRequest(**LONG))
            while (job := svc.get(job["id"]) or job)["status"] not in FINAL:
                time.sleep(0.1)
            assert job["status"] == "done", job
            before, _ = rss_mb()
            t0 = time.perf_counter()
            size = 0
            for _ in range(REQUESTS):
                if mode == "inprocess":
                    size = len(in_process(job))
                else:
                    size = len(asyncio.run(svc.run_report(job["id"], "html")).data)
            seconds = time.perf_counter() - t0
            after, peak = rss_mb()
        finally:
            svc.close()
    result(bench="renders", mode=mode, requests=REQUESTS, rss_before_mb=round(before, 1),
           rss_after_mb=round(after, 1), rss_peak_mb=round(peak, 1),
           seconds_per_request=round(seconds / REQUESTS, 2), report_bytes=size)


if __name__ == "__main__":
    main()
