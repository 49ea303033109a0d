"""Load and compile time of a long chain of summers: linear in the patch, or not.

An inline patch may be as large as the request limit allows (some 8,000
elements); loading and compiling it must take time proportional to its size.
For 1,000, 2,000, 4,000 and 8,000 chained summers (written in reverse order,
so that the dependency order is the whole chain deep) this prints the time to
load and compile and the ratio of each time to the one before: about 2 per
doubling is linear, about 4 would be quadratic.  Ends with one ``RESULT`` line.

    python bench/compile.py [--repeat 2]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import best_of, result  # noqa: E402
from beac.engine.compile import compile_patch  # noqa: E402
from beac.engine.patch import loads_patch  # noqa: E402

SIZES = (1000, 2000, 4000, 8000)


def chain_patch(n: int) -> str:
    """``n`` summers, each reading the one before, the first a 1 V reference; last first."""
    blocks = [f'[elements.S{i}]\ntype = "summer"\ninputs = ["{f"S{i - 1}" if i > 1 else "R"}"]\n'
              for i in range(n, 0, -1)]
    return ('[patch]\ntitle = "chain"\n[elements.R]\ntype = "reference"\nvolts = 1\n'
            + "".join(blocks))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2, help="best of this many runs per size")
    args = ap.parse_args()
    times: dict[str, float] = {}
    ratios: dict[str, float] = {}
    prev = None
    print(f"{'elements':>8} {'seconds':>8} {'ratio':>6}")
    for n in SIZES:
        text = chain_patch(n)
        t, net = best_of(lambda text=text: compile_patch(loads_patch(text)), args.repeat)
        assert net.ops.shape[0] == n + 1
        ratio = t / prev if prev else float("nan")
        print(f"{n:>8} {t:>8.3f} {ratio:>6.2f}")
        times[str(n)] = round(t, 4)
        if prev:
            ratios[str(n)] = round(ratio, 2)
        prev = t
    result(bench="compile", seconds=times, ratio_per_doubling=ratios)


if __name__ == "__main__":
    main()
