"""Load and compile time of a long chain of summers: linear in the patch, or not.

An inline patch may be as large as the request limit allows (some 8,000
elements); loading and compiling it must take time proportional to its size.
For 1,000, 2,000, 4,000 and 8,000 chained summers (written in reverse order,
so that the dependency order is the whole chain deep) this prints the time to
load and compile and the ratio of each time to the one before: about 2 per
doubling is linear, about 4 would be quadratic.  The ratio is taken of the
process's CPU time (best of ``--repeat``), which other work on a shared machine
does not inflate; the wall time is printed beside it.  Ends with one ``RESULT``
line.

    python bench/compile.py [--repeat 2]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import result  # noqa: E402
from beac.engine.compile import compile_patch  # noqa: E402
from beac.engine.patch import loads_patch  # noqa: E402

SIZES = (1000, 2000, 4000, 8000)


def chain_patch(n: int) -> str:
    """``n`` summers, each reading the one before, the first a 1 V reference; last first."""
    blocks = [f'[elements.S{i}]\ntype = "summer"\ninputs = ["{f"S{i - 1}" if i > 1 else "R"}"]\n'
              for i in range(n, 0, -1)]
    return ('[patch]\ntitle = "chain"\n[elements.R]\ntype = "reference"\nvolts = 1\n'
            + "".join(blocks))


def _timed(text: str, repeat: int) -> tuple[float, float, int]:
    """Best CPU and wall seconds of loading and compiling ``text``, and its op count."""
    cpu = wall = float("inf")
    ops = 0
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        net = compile_patch(loads_patch(text))
        cpu = min(cpu, time.process_time() - c0)
        wall = min(wall, time.perf_counter() - w0)
        ops = net.ops.shape[0]
    return cpu, wall, ops


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs per size")
    args = ap.parse_args()
    cpu_s: dict[str, float] = {}
    wall_s: dict[str, float] = {}
    ratios: dict[str, float] = {}
    prev = None
    print(f"{'elements':>8} {'cpu s':>8} {'wall s':>8} {'ratio':>6}")
    for n in SIZES:
        cpu, wall, ops = _timed(chain_patch(n), args.repeat)
        assert ops == n + 1
        ratio = cpu / prev if prev else float("nan")
        print(f"{n:>8} {cpu:>8.3f} {wall:>8.3f} {ratio:>6.2f}")
        cpu_s[str(n)], wall_s[str(n)] = round(cpu, 4), round(wall, 4)
        if prev:
            ratios[str(n)] = round(ratio, 2)
        prev = cpu
    result(bench="compile", cpu_seconds=cpu_s, wall_seconds=wall_s, ratio_per_doubling=ratios)


if __name__ == "__main__":
    main()
