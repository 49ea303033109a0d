"""Where pescara's generated kernel spends its time, part by part.

The generated second tier is compiled again with one call of its source made twice in
a row (the work of a step's stages, of a probe on the interpolant, ...).  Each call
chosen here gives the same result when repeated, so the run is unchanged (checked: the
same steps, events and final state as the kernel as generated), and the extra kernel
time is that part's own cost, measured inside the whole run with its caches and branches
as they are.  The base kernel and the variants run interleaved, best of ``--rounds``.

    python bench/kernel_parts.py [--rounds 30]

Each variant compiles in a temporary directory (about 10 s each).  A part's figure moves
by about 0.05 ms between runs on a shared machine of two cores (the run takes 1.8 ms).
The rest of the kernel's time (``other``) is what no part covers: resolving switchings,
sampling, moving the integrator's point, and the calls between the phases.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import result  # noqa: E402
from beac.engine import codegen  # noqa: E402
from beac.engine.integrate import SolverOptions  # noqa: E402
from beac.engine.machine import Machine  # noqa: E402

REAL_S = 6.0          # pescara's real seconds a run covers, as in bench/engine.py
RTOL = 1e-5           # the engine's tolerance there

# part -> (the generated function, the statement in it that is made twice)
PARTS = {
    "stages": ("_try_step", "_stages(y, h, K, ytmp, p, modes, relay_state, dyt)"),
    "step_end_evaluation": ("_try_step",
                            "evaluate(p, ynew, modes, relay_state, v, raw, aux, dyt, dr)"),
    "detect_scan": ("_detect",
                    "scan(p, ynew, v, raw, aux, dr, modes, relay_state, lamp_on, gnew, gexp)"),
    "dense_output": ("_keep_segment",
                     "_dense(p, modes, relay_state, h, y, ynew, f, dyt, K, seg_F, yq, ytmp)"),
    "locate": ("advance", "t_first = _locate(net, st, wk, t, h, t_new) if any_cross else np.inf"),
    "probe_evaluation": ("_guard_at", "evaluate(p, yq, modes, relay_state, v, raw, aux, dyt, dr)"),
    "cascade_scan": ("_resolve",
                     "scan(p, y, v, raw, aux, dr, modes, relay_state, lamp_on, gv1, ge1)"),
}
# (a call the compiler inlines, such as the interpolation's, cannot be timed this way: the
# repeated copy computes what the first one stored, and is optimised away)
INSIDE = {"probe_evaluation": "locate"}
"""Parts that are a share of another part (a probe's evaluation is inside locate)."""


def doubled(source: str, function: str, statement: str) -> str:
    """``source`` with ``statement`` written twice where it stands in ``function``."""
    m = re.search(rf"^def {re.escape(function)}\(.*?(?=^@njit|^def |\Z)", source,
                  re.DOTALL | re.MULTILINE)
    if m is None:
        raise SystemExit(f"the generated kernel has no function {function}: update PARTS")
    body = m.group(0)
    lines = [ln for ln in body.splitlines(keepends=True) if ln.strip() == statement]
    if len(lines) != 1:
        raise SystemExit(f"{function} has {len(lines)} lines '{statement}' (one expected): "
                         "update PARTS to the generated source")
    return source[:m.start()] + body.replace(lines[0], lines[0] * 2) + source[m.end():]


def load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = mod
    spec.loader.exec_module(mod)
    return mod


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=30)
    args = ap.parse_args()
    base = Machine("pescara")
    T = REAL_S * base.alpha_t
    kernel = codegen.load(base.net, codegen.FULL)      # its functions of the patch loaded
    source = codegen.module_path(base.net, codegen.FULL).read_text(encoding="utf-8")

    def run(mod):
        m = Machine("pescara", options=SolverOptions(rtol=RTOL, atol=RTOL, sample_dt=T),
                    kernel=mod)
        ch = m.run_until(T)
        return m.sim.kernel_seconds, (dict(m.sim.stats), [e.t for e in ch.events],
                                      m.sim.state.tolist())

    as_generated = run(kernel)[1]
    with tempfile.TemporaryDirectory(prefix="beac-kernel-parts-") as tmp:
        mods = {"as generated": kernel}
        for part, (fn, stmt) in PARTS.items():
            path = Path(tmp) / f"beac_parts_{part}.py"
            path.write_text(doubled(source, fn, stmt), encoding="utf-8")
            t0 = time.perf_counter()
            mods[part] = load(path)
            if run(mods[part])[1] != as_generated:
                raise SystemExit(f"repeating {stmt!r} changed the run: it is not a part "
                                 "this bench can time")
            print(f"compiled the variant '{part}' in {time.perf_counter() - t0:.1f} s",
                  flush=True)
        best = dict.fromkeys(mods, np.inf)
        for _ in range(args.rounds):
            for name, mod in mods.items():
                best[name] = min(best[name], run(mod)[0])
    stats = as_generated[0]
    k0 = best["as generated"]
    cost = {part: max(best[part] - k0, 0.0) for part in PARTS}
    other = k0 - sum(c for part, c in cost.items() if part not in INSIDE)
    print(f"pescara, {REAL_S} s real, rtol {RTOL:g}: kernel {1e3 * k0:.3f} ms a run "
          f"({stats['steps']} steps, {stats['rejected']} rejected, "
          f"{stats['rhs_evaluations']} evaluations)")
    for part, c in cost.items():
        within = f"  (of {INSIDE[part]})" if part in INSIDE else ""
        print(f"  {part:<22} {1e3 * c:7.3f} ms  {c / k0:6.1%}{within}")
    print(f"  {'other':<22} {1e3 * other:7.3f} ms  {other / k0:6.1%}")
    result(kernel_ms=round(1e3 * k0, 4), other_share=round(other / k0, 3),
           **{f"{part}_share": round(c / k0, 3) for part, c in cost.items()},
           steps=stats["steps"], rejected=stats["rejected"],
           rhs_evaluations=stats["rhs_evaluations"])


if __name__ == "__main__":
    main()
