"""Engine against a plain ``solve_ivp`` baseline, in one process.

For each patch the same physics is solved twice: by the BEAC engine (the
patch, in volts) and by ``scipy.integrate.solve_ivp`` written directly in
physical units with terminal events and restarts (the way one would write it
without this project).  Both run at the same tolerance; each one's error is
measured against the closed form.  Prints a table and one ``RESULT`` line.

pescara runs on every kernel: ``engine_cycles_per_s`` and ``speedup`` are the
generated kernel's second tier (:mod:`beac.engine.codegen`), ``quick_cycles_per_s`` its
first tier's, ``interpreter_cycles_per_s`` and ``interpreter_speedup`` the op-table
interpreter's (all give the same numbers bit for bit, so they run at the same
tolerance).  They and the baseline are timed in interleaved rounds, each kernel's best of
``RUNS_PER_ROUND`` runs a round beside one baseline run; the figures are the best of all
rounds, and ``speedup_per_round`` each round's own ratio (how far the machine's drift
moves it).  Beside them, in the same rounds, runs ``bench/handwritten.py``: the same
model as the baseline, solved the engine's way by one compiled solver written for it
alone (``handwritten_cycles_per_s``; ``engine_over_handwritten``, the engine's speed as a
share of it, which the machine's drift moves less than the ratio to ``solve_ivp``, since
both are compiled code).  The generated kernel's compile times are measured in subprocesses against
the interpreter's, in the same run: a cold compile of each one's ``advance`` (for the
first tier, ``generated_cold_compile_s``, with the kernel it shares with every patch
already compiled, as for every patch but the first after an install; that first one
is ``first_kernel_after_install_cold_compile_s``; for the second tier,
``generated_full_cold_compile_s``, after the first, whose compiled functions of the
patch it loads, as a server compiles them; ``generated_both_tiers_cold_compile_s``,
the two together: a new patch's wait for its fastest kernel), and a cached load (the
module imported and its compiled ``advance`` loaded from numba's cache, by a process
that has numba imported already, as a server has).

    python bench/engine.py [--cycles 50]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent))
import handwritten  # noqa: E402
from _common import best_of, result  # noqa: E402
from beac.engine import codegen  # noqa: E402
from beac.engine.integrate import SolverOptions  # noqa: E402
from beac.engine.machine import Machine  # noqa: E402

W = 2 * np.pi
X0, A = 10.5 / 12, 8.5 / 12          # ft, the artificial stroke
K, P_P, X_P = 1.4, 30.0 * 144, 15.0 / 12
C_F, V_F = 50.0, 5.0                 # friction patch: lbf, lbf·s/ft


def stroke(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return X0 + A * np.cos(W * t), -A * W * np.sin(W * t)


# -- baselines ------------------------------------------------------------------
def with_restarts(rhs, ev, y0: np.ndarray, T: float, rtol: float, dt: float, direction,
                  sample, on_event) -> tuple[np.ndarray, np.ndarray]:
    """solve_ivp to ``T`` with one terminal event, restarting just past each crossing.

    ``direction()`` gives the event's direction in the present mode (so a restart never
    finds its own event again), ``sample(Y)`` what to record from the dense output on
    the grid ``k * dt``, ``on_event(t, y) -> y`` switches the mode and returns the state
    to restart from.
    """
    t0 = 0.0
    ts, vs = [], []
    grid = np.arange(0.0, T + dt / 2, dt)
    while t0 < T:
        ev.direction = direction()
        sol = solve_ivp(rhs, (t0, T), y0, method="DOP853", rtol=rtol, atol=rtol * 1e-3,
                        events=ev, dense_output=True)
        t1 = float(sol.t[-1])
        sel = grid[(grid >= t0) & (grid <= t1)]
        if sel.size:
            ts.append(sel)
            vs.append(sample(sol.sol(sel)))
        grid = grid[grid > t1]
        if sol.status != 1:
            break
        y0 = on_event(t1, sol.y_events[0][0].copy())
        t0 = float(np.nextafter(t1, np.inf))
    return np.concatenate(ts), np.concatenate(vs)


def baseline_isentropic(T: float, rtol: float, dt: float) -> tuple[np.ndarray, np.ndarray, int]:
    """[xi, v, P] with the IC relay as a terminal event and a restart."""
    held = [X0 + A > X_P]
    n_ev = [0]

    def rhs(t: float, y: np.ndarray) -> list[float]:
        x = X0 + y[0]
        dP = 0.0 if held[0] else -K * y[2] * y[1] / x
        return [y[1], -W * W * y[0], dP]

    def ev(t: float, y: np.ndarray) -> float:
        return X0 + y[0] - X_P
    ev.terminal = True  # type: ignore[attr-defined]

    def on_event(t: float, y: np.ndarray) -> np.ndarray:
        n_ev[0] += 1
        held[0] = not held[0]
        if held[0]:
            y[2] = P_P
        return y

    # held while x > x_p: the next crossing is downwards, and vice versa
    ts, ps = with_restarts(rhs, ev, np.array([A, 0.0, P_P]), T, rtol, dt,
                           lambda: -1.0 if held[0] else 1.0, lambda Y: Y[2], on_event)
    return ts, ps, n_ev[0]


def baseline_friction(T: float, rtol: float, dt: float) -> tuple[np.ndarray, np.ndarray, list]:
    """[xi, v] with the friction force's sign as a mode, switched by events."""
    sign = [-1.0]
    sw: list[float] = []

    def rhs(t: float, y: np.ndarray) -> list[float]:
        return [y[1], -W * W * y[0]]

    def ev(t: float, y: np.ndarray) -> float:
        return y[1]
    ev.terminal = True  # type: ignore[attr-defined]

    def on_event(t: float, y: np.ndarray) -> np.ndarray:
        sw.append(t)
        sign[0] = -sign[0]
        return y

    # moving inwards (v < 0) the next reversal is upwards, and vice versa
    ts, fs = with_restarts(rhs, ev, np.array([A, 0.0]), T, rtol, dt,
                           lambda: 1.0 if sign[0] < 0 else -1.0,
                           lambda Y: -C_F * sign[0] - V_F * Y[1], on_event)
    return ts, fs, sw


# -- engine runs ------------------------------------------------------------------
def engine_run(patch: str, T: float, rtol: float, dt: float, assign: dict | None = None):
    m = Machine(patch, options=SolverOptions(rtol=rtol, atol=rtol, sample_dt=dt))
    if assign:
        m.assign(assign)
    return m, m.run_until(T)


PES: dict[str, float] = {}
PESCARA_REAL_S = 6.0     # 60 cycles of the real machine at its ~560 cpm
ROUNDS = 5               # rounds of pescara's timed runs (see bench_pescara)
RUNS_PER_ROUND = 5       # runs of each kernel a round (and one of the baseline)


def _fp(m: dict) -> tuple[float, float]:
    return m["frequency_cpm"], m["stroke_in"]


def bench_pescara() -> tuple[str, float, float, float, float]:
    """pescara: the loosest tolerance of each that keeps frequency and stroke within
    1e-4 of a converged reference, then cycles per wall-second at that tolerance."""
    from beac.analysis.reference import reference_for
    from beac.analysis.runs import RunResult
    from beac.engine import kernel as Kn

    base = Machine("pescara")
    ref, data = reference_for(base, PESCARA_REAL_S, rtol=1e-12)
    f0, s0 = _fp(ref.metrics(data))
    T = PESCARA_REAL_S * base.alpha_t

    gen = codegen.load(base.net)
    quick = codegen.load(base.net, codegen.QUICK)

    def engine(rtol: float):
        m = Machine("pescara", options=SolverOptions(rtol=rtol, atol=rtol, sample_dt=T),
                    kernel="interpreter")
        ch = m.run_until(T)
        return m, ch, _fp(RunResult(m, ch, T).metrics())

    def engine_run(rtol: float, kernel=gen):
        """The run alone: the patch is loaded and compiled once, before the clock starts
        (a sweep or a console session pays that once, not per cycle)."""
        m = Machine("pescara", options=SolverOptions(rtol=rtol, atol=rtol, sample_dt=T),
                    kernel=kernel)
        t0 = time.perf_counter()
        ch = m.run_until(T)
        return time.perf_counter() - t0, (m, ch, _fp(RunResult(m, ch, T).metrics()))

    def within(fs: tuple[float, float]) -> tuple[float, float]:
        return abs(fs[0] / f0 - 1), abs(fs[1] / s0 - 1)

    def by_hand(rtol: float):
        t0 = time.perf_counter()
        out = handwritten.solve(data, PESCARA_REAL_S, rtol)
        return time.perf_counter() - t0, out

    tols = [1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10]
    e_rtol = next(r for r in tols if max(within(engine(r)[2])) < 1e-4)
    b_rtol = next(r for r in tols
                  if max(within(_fp(reference_for(base, PESCARA_REAL_S, rtol=r)[0]
                                    .metrics(data)))) < 1e-4)
    h_rtol = next(r for r in tols if max(within(_fp(by_hand(r)[1][0]))) < 1e-4)
    # rounds of each kernel's runs and one baseline run, interleaved: this machine's speed
    # drifts by a third within a minute (one pescara run of the second tier read 2.3 ms
    # and 3.3 ms a few seconds apart), and timed one after the other, a drift between
    # them fell on their ratio.  A run of the kernel is a few milliseconds, the
    # baseline's half a second: the kernel's best of RUNS_PER_ROUND a round is taken
    # against the one baseline run of the same round
    rounds = []
    for _ in range(ROUNDS):
        gen_r = min((engine_run(e_rtol) for _ in range(RUNS_PER_ROUND)), key=lambda r: r[0])
        int_r = min((engine_run(e_rtol, "interpreter") for _ in range(RUNS_PER_ROUND)),
                    key=lambda r: r[0])
        quick_r = min((engine_run(e_rtol, quick) for _ in range(RUNS_PER_ROUND)),
                      key=lambda r: r[0])
        hand_r = min((by_hand(h_rtol) for _ in range(RUNS_PER_ROUND)), key=lambda r: r[0])
        base_r = best_of(lambda: reference_for(base, PESCARA_REAL_S, rtol=b_rtol), repeat=1)
        rounds.append((gen_r, int_r, quick_r, base_r, hand_r))
    t_e, (m, ch, fs) = min((r[0] for r in rounds), key=lambda r: r[0])
    t_i, (mi, chi, fsi) = min((r[1] for r in rounds), key=lambda r: r[0])
    t_q, (mq, chq, fsq) = min((r[2] for r in rounds), key=lambda r: r[0])
    per_round = [r[3][0] / r[0][0] for r in rounds]
    # the hand-written solver's time over the engine's: the engine's speed as a share of
    # one compiled solver of this model alone, which the machine's drift moves alike
    hand_per_round = [r[4][0] / r[0][0] for r in rounds]
    t_h, (fh_metrics, h_counts) = min((r[4] for r in rounds), key=lambda r: r[0])
    assert mi.sim.kernel is not m.sim.kernel and mq.sim.kernel is quick
    assert fsq == fs and [e.t for e in chq.events] == [e.t for e in ch.events], \
        "the generated kernel's two tiers disagree"
    assert fsi == fs and [e.t for e in chi.events] == [e.t for e in ch.events], \
        "the generated kernel and the interpreter disagree"
    t_b, (rb, _) = min((r[3] for r in rounds), key=lambda r: r[0])
    cycles = ref.metrics(data)["cycles"] + 1
    fb = _fp(rb.metrics(data))
    # where one engine cycle goes
    y = m.sim.state
    n_rep = 200_000

    def rhs_us(kern) -> float:
        kern.time_rhs(m.net.ops, m.net.args, m.net.seq, m.sim.p, y, m.sim.b.modes,
                      m.sim.b.relay_state, m.net.n_signals, 10)
        t_rhs, _ = best_of(lambda: kern.time_rhs(m.net.ops, m.net.args, m.net.seq, m.sim.p, y,
                                                 m.sim.b.modes, m.sim.b.relay_state,
                                                 m.net.n_signals, n_rep))
        return t_rhs / n_rep * 1e6

    interp_rhs_us = rhs_us(Kn)
    rhs_us = rhs_us(gen)
    n_rhs = m.sim.stats["rhs_evaluations"]
    run_s = m.sim.kernel_seconds
    t_run = t_e
    PES.update(
        engine_rtol=e_rtol, baseline_rtol=b_rtol, freq_rel_err=within(fs)[0],
        stroke_rel_err=within(fs)[1], b_freq_rel_err=within(fb)[0],
        b_stroke_rel_err=within(fb)[1], cycle_ms=1e3 * t_run / cycles,
        rhs_share=n_rhs * rhs_us * 1e-6 / t_run,
        kernel_other_share=max(run_s - n_rhs * rhs_us * 1e-6, 0.0) / t_run,
        python_share=max(t_run - run_s, 0.0) / t_run, rhs_us=rhs_us,
        rhs_per_cycle=n_rhs / cycles, events_per_cycle=len(ch.events) / cycles,
        interpreter_cycles_per_s=cycles / t_i, interpreter_speedup=t_b / t_i,
        quick_cycles_per_s=cycles / t_q, quick_speedup=t_b / t_q,
        interpreter_rhs_us=interp_rhs_us, speedup_per_round=per_round,
        handwritten_cycles_per_s=cycles / t_h, handwritten_speedup=t_b / t_h,
        handwritten_rtol=h_rtol, handwritten_rel_err=max(within(_fp(fh_metrics))),
        handwritten_rhs_per_cycle=h_counts["rhs_evaluations"] / cycles,
        engine_over_handwritten=t_h / t_e, engine_over_handwritten_per_round=hand_per_round,
        **compile_times(base))
    return ("pescara", cycles / t_e, cycles / t_b, max(within(fs)), max(within(fb)))


def _timed_subprocess(code: str, env: dict[str, str], *args: str) -> float:
    """Wall time a subprocess reports for its ``code`` (it prints one number)."""
    out = subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True,
                         text=True, check=True, timeout=1200)
    return float(out.stdout.split()[-1])


_LOAD = ("import importlib.util, sys, time\n"
         "import numba, numpy, scipy.integrate\n"
         "t = time.perf_counter()\n"
         "spec = importlib.util.spec_from_file_location(sys.argv[2], sys.argv[1])\n"
         "mod = importlib.util.module_from_spec(spec)\n"
         "sys.modules[sys.argv[2]] = mod\n"
         "spec.loader.exec_module(mod)\n"
         "mod.warm(False)\n"
         "print(time.perf_counter() - t)\n")
_INTERP = ("import sys, time\n"
           "import numba, numpy, scipy.integrate\n"
           "t = time.perf_counter()\n"
           "from beac.engine import kernel\n"
           "kernel.warm(False)\n"
           "print(time.perf_counter() - t)\n")


def compile_times(base: Machine) -> dict[str, float]:
    """pescara's generated kernel compiled cold and loaded cached, each in a fresh
    subprocess, beside the interpreter's kernel compiled cold and loaded cached.

    The first tier of a new patch compiles the patch's own functions only, once the
    shared kernel is compiled: into an empty cache the first tier of fig06 goes first
    (the shared kernel with it, as after an install), then pescara's first tier (the
    target: the time a new patch waits for its generated kernel), then its second (which
    loads the patch's functions the first compiled, as a server compiles the two)."""
    env = dict(os.environ)
    server = str(Path(codegen.__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join([server, env.get("PYTHONPATH", "")])
    first = Machine("fig06_mass_spring").net
    with tempfile.TemporaryDirectory(prefix="beac-bench-kernels-") as tmp:
        old = os.environ.get(codegen.CACHE_ENV)
        os.environ[codegen.CACHE_ENV] = tmp
        try:
            paths = [codegen.module_path(first, codegen.QUICK),
                     codegen.module_path(base.net, codegen.QUICK),
                     codegen.module_path(base.net, codegen.FULL)]
        finally:
            if old is None:
                del os.environ[codegen.CACHE_ENV]
            else:
                os.environ[codegen.CACHE_ENV] = old
        shared, quick, full = (_timed_subprocess(_LOAD, env, str(p), p.stem) for p in paths)
        quick_cached, full_cached = (
            min(_timed_subprocess(_LOAD, env, str(p), p.stem) for _ in range(3))
            for p in paths[1:])
        i_cached = min(_timed_subprocess(_INTERP, env) for _ in range(3))
        i_cold = _timed_subprocess(_INTERP, dict(env, NUMBA_CACHE_DIR=str(Path(tmp) / "nb")))
    return {"generated_cold_compile_s": quick, "generated_full_cold_compile_s": full,
            "generated_both_tiers_cold_compile_s": quick + full,
            "first_kernel_after_install_cold_compile_s": shared,
            "generated_cached_load_s": full_cached, "generated_quick_cached_load_s": quick_cached,
            "interpreter_cold_compile_s": i_cold, "interpreter_cached_load_s": i_cached}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cycles", type=int, default=50)
    ap.add_argument("--rtol", type=float, default=1e-10)
    args = ap.parse_args()
    T = float(args.cycles)      # the artificial stroke runs at 1 cycle per computer second
    dt = 0.01
    rows = []

    # isentropic: error of P against the closed form P_p (x_p/x)^k in the free phase
    def iso_engine():
        return engine_run("fig09_isentropic", T, args.rtol, dt)

    t_e, (m, ch) = best_of(iso_engine)
    x_e, _ = stroke(ch.times)
    P_e = m.physical(ch.values, "P_E") * 144
    free = x_e < X_P - 1e-9
    exact = P_P * (X_P / x_e[free]) ** K
    err_e = float(np.max(np.abs(P_e[free] - exact)) / np.max(exact))
    t_b, (tb, Pb, _) = best_of(lambda: baseline_isentropic(T, args.rtol, dt))
    xb, _ = stroke(tb)
    freeb = xb < X_P - 1e-9
    err_b = float(np.max(np.abs(Pb[freeb] - P_P * (X_P / xb[freeb]) ** K)) / np.max(exact))
    rows.append(("fig09_isentropic", T / t_e, T / t_b, err_e, err_b))

    # friction: error of the switching times against the velocity reversals k/2
    t_e2, (m2, ch2) = best_of(lambda: engine_run("fig23_friction", T, args.rtol, dt))
    sw_e = np.array([e.t for e in ch2.events if e.element == "A13" and e.kind == "comparator"])
    err_e2 = float(np.max(np.abs(sw_e - 0.5 * np.arange(1, len(sw_e) + 1))))
    t_b2, (_, _, sw_b) = best_of(lambda: baseline_friction(T, args.rtol, dt))
    sw_b = np.array(sw_b)
    err_b2 = float(np.max(np.abs(sw_b - 0.5 * np.arange(1, len(sw_b) + 1))))
    rows.append(("fig23_friction", T / t_e2, T / t_b2, err_e2, err_b2))

    rows.append(bench_pescara())

    print(f"{'patch':<20} {'engine cyc/s':>13} {'solve_ivp cyc/s':>16} {'speedup':>8} "
          f"{'engine err':>11} {'baseline err':>13}")
    for name, ce, cb, ee, eb in rows:
        print(f"{name:<20} {ce:>13.1f} {cb:>16.1f} {ce / cb:>8.1f} {ee:>11.2e} {eb:>13.2e}")
    print("errors: isentropic = max |P − P_p (x_p/x)^k| / max P; friction = max switching-time "
          "error, s; pescara = max relative error of frequency and stroke against a converged "
          "reference (rtol 1e-12)")
    pe = rows[2]
    print(f"pescara: engine at rtol {PES['engine_rtol']:g}, baseline (solve_ivp, events, restarts) "
          f"at rtol {PES['baseline_rtol']:g}; one engine cycle costs "
          f"{PES['cycle_ms']:.3f} ms: right-hand side {PES['rhs_share']:.0%}, steps, guards and "
          f"event location {PES['kernel_other_share']:.0%}, Python {PES['python_share']:.0%} "
          f"({PES['rhs_per_cycle']:.0f} evaluations of {PES['rhs_us']:.2f} µs, "
          f"{PES['events_per_cycle']:.1f} events a cycle)")
    print("pescara speedup in each round (the round's best kernel run against its baseline "
          f"run): {', '.join(f'{x:.0f}' for x in PES['speedup_per_round'])}")
    print(f"pescara by hand (bench/handwritten.py, rtol {PES['handwritten_rtol']:g}, within "
          f"{PES['handwritten_rel_err']:.1e}): {PES['handwritten_cycles_per_s']:.0f} cycles/s "
          f"({PES['handwritten_speedup']:.0f}x solve_ivp, "
          f"{PES['handwritten_rhs_per_cycle']:.0f} evaluations a cycle against the engine's "
          f"{PES['rhs_per_cycle']:.0f}); the engine runs at "
          f"{PES['engine_over_handwritten']:.2f} of its speed (rounds: "
          f"{', '.join(f'{x:.2f}' for x in PES['engine_over_handwritten_per_round'])})")
    print(f"pescara kernels: generated {pe[1]:.0f} cycles/s ({pe[1] / pe[2]:.0f}x solve_ivp, "
          f"one evaluation {PES['rhs_us']:.3f} µs), interpreter "
          f"{PES['interpreter_cycles_per_s']:.0f} cycles/s ({PES['interpreter_speedup']:.0f}x, "
          f"{PES['interpreter_rhs_us']:.3f} µs), first tier {PES['quick_cycles_per_s']:.0f} "
          f"cycles/s ({PES['quick_speedup']:.0f}x)")
    print(f"pescara compiles: first tier cold {PES['generated_cold_compile_s']:.1f} s (the "
          f"shared kernel compiled; the first kernel after an install, fig06's with the "
          f"shared kernel: {PES['first_kernel_after_install_cold_compile_s']:.1f} s), second "
          f"tier cold {PES['generated_full_cold_compile_s']:.1f} s after it (both: "
          f"{PES['generated_both_tiers_cold_compile_s']:.1f} s; interpreter's "
          f"{PES['interpreter_cold_compile_s']:.1f} s); loaded cached: second tier "
          f"{PES['generated_cached_load_s']:.2f} s, first "
          f"{PES['generated_quick_cached_load_s']:.2f} s (interpreter's "
          f"{PES['interpreter_cached_load_s']:.2f} s)")
    result(isentropic_engine_cycles_per_s=rows[0][1], isentropic_baseline_cycles_per_s=rows[0][2],
           isentropic_speedup=rows[0][1] / rows[0][2], isentropic_engine_err=rows[0][3],
           isentropic_baseline_err=rows[0][4], friction_engine_cycles_per_s=rows[1][1],
           friction_baseline_cycles_per_s=rows[1][2], friction_speedup=rows[1][1] / rows[1][2],
           friction_engine_err=rows[1][3], friction_baseline_err=rows[1][4], rtol=args.rtol,
           cycles=args.cycles, engine_cycles_per_s=pe[1], baseline_cycles_per_s=pe[2],
           speedup=pe[1] / pe[2],
           speedup_per_round=[round(x, 1) for x in PES["speedup_per_round"]],
           handwritten_cycles_per_s=PES["handwritten_cycles_per_s"],
           handwritten_speedup=PES["handwritten_speedup"],
           handwritten_rtol=PES["handwritten_rtol"],
           handwritten_rel_err=PES["handwritten_rel_err"],
           handwritten_rhs_per_cycle=PES["handwritten_rhs_per_cycle"],
           engine_over_handwritten=PES["engine_over_handwritten"],
           engine_over_handwritten_per_round=[
               round(x, 3) for x in PES["engine_over_handwritten_per_round"]],
           freq_rel_err=PES["freq_rel_err"],
           stroke_rel_err=PES["stroke_rel_err"], baseline_freq_rel_err=PES["b_freq_rel_err"],
           baseline_stroke_rel_err=PES["b_stroke_rel_err"], engine_rtol=PES["engine_rtol"],
           baseline_rtol=PES["baseline_rtol"], cycle_ms=PES["cycle_ms"],
           rhs_share=PES["rhs_share"], kernel_other_share=PES["kernel_other_share"],
           python_share=PES["python_share"], rhs_us=PES["rhs_us"],
           interpreter_cycles_per_s=PES["interpreter_cycles_per_s"],
           interpreter_speedup=PES["interpreter_speedup"],
           interpreter_rhs_us=PES["interpreter_rhs_us"],
           generated_over_interpreter=pe[1] / PES["interpreter_cycles_per_s"],
           quick_cycles_per_s=PES["quick_cycles_per_s"], quick_speedup=PES["quick_speedup"],
           generated_full_cold_compile_s=PES["generated_full_cold_compile_s"],
           generated_both_tiers_cold_compile_s=PES["generated_both_tiers_cold_compile_s"],
           first_kernel_after_install_cold_compile_s=PES[
               "first_kernel_after_install_cold_compile_s"],
           generated_quick_cached_load_s=PES["generated_quick_cached_load_s"],
           generated_cold_compile_s=PES["generated_cold_compile_s"],
           generated_cached_load_s=PES["generated_cached_load_s"],
           interpreter_cold_compile_s=PES["interpreter_cold_compile_s"],
           interpreter_cached_load_s=PES["interpreter_cached_load_s"],
           cold_compile_vs_interpreter=(PES["generated_cold_compile_s"]
                                        / PES["interpreter_cold_compile_s"]),
           cached_load_vs_interpreter=(PES["generated_cached_load_s"]
                                       / PES["interpreter_cached_load_s"]))


if __name__ == "__main__":
    main()
