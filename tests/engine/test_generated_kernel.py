"""The generated kernel against the interpreter, the reference implementation.

Every patch of the library runs through both and must give the same sample
times and values, events (time, kind, element, value and the signals carried),
final states, lamps and solver statistics **bit for bit**: the generated code
does the interpreter's floating-point operations in the interpreter's order
(the same expressions, inputs accumulated in the same order, no fast-math), so
nothing is reassociated and no tolerance is needed.

The generated kernels are compiled once into the kernel cache (``$BEAC_KERNEL_CACHE``
or the default, see :func:`beac.engine.codegen.cache_dir`) and loaded from it on
later runs; the cache key covers the kernel's source, so a stale one is never used.
"""

from __future__ import annotations

import hashlib
import os
import threading
import time
from concurrent.futures import Future
from types import ModuleType

import numpy as np
import pytest

from beac.engine import codegen
from beac.engine import kernel as K
from beac.engine.compile import compile_patch
from beac.engine.errors import SettingError
from beac.engine.integrate import Chunk, Simulation
from beac.engine.machine import Machine
from beac.engine.patch import list_patches

PATCHES = {p.id: p for p in list_patches()}
EVENTS: dict[str, int] = {}


@pytest.fixture(scope="module")
def kernels() -> dict[str, ModuleType]:
    return {}


def leaf(kern: ModuleType, name: str, *args: object) -> object:
    """Call the function ``name`` of ``kern`` with the interpreter's arguments: a generated
    module's leaf (``codegen.LEAVES``) takes only those it reads, in the same order."""
    if kern is K:
        return getattr(K, name)(*args)
    params = next(lf for lf in codegen.LEAVES if lf.name == name).parameters()
    assert len(params) == len(args)
    return getattr(kern, name)(*(a for a, (_, _, passed) in zip(args, params, strict=True)
                                 if passed))


def generated(pid: str, kernels: dict, tier: int = codegen.FULL) -> ModuleType:
    if (pid, tier) not in kernels:
        kernels[pid, tier] = codegen.load(compile_patch(PATCHES[pid]), tier)
    return kernels[pid, tier]


def _run(m: Machine, ends: list[float], change: dict | None = None) -> list[Chunk]:
    out = []
    for k, t in enumerate(ends):
        if change and k == 1:
            m.assign(change)            # a setting changed between chunks
        out.append(m.run_until(t))
    return out


def _same(a: list[Chunk], b: list[Chunk]) -> int:
    n_ev = 0
    for ca, cb in zip(a, b, strict=True):
        assert ca.status == cb.status and ca.message == cb.message
        assert np.array_equal(ca.times, cb.times)
        assert np.array_equal(ca.values, cb.values)
        assert np.array_equal(ca.state, cb.state)
        assert [(e.t, e.kind, e.element, e.value) for e in ca.events] == \
               [(e.t, e.kind, e.element, e.value) for e in cb.events]
        for ea, eb in zip(ca.events, cb.events, strict=True):
            assert np.array_equal(ea.signals, eb.signals)
        n_ev += len(ca.events)
    return n_ev


def _pot_change(pid: str) -> dict[str, float]:
    m = Machine(PATCHES[pid], mode="RESET", kernel="interpreter")
    name, val = next(iter(m.pot_values().items()))
    return {name: round(val * 0.97, 6)}


@pytest.mark.parametrize("tier", [codegen.QUICK, codegen.FULL])
@pytest.mark.parametrize("pid", sorted(PATCHES))
def test_every_patch_gives_the_interpreters_results_bit_for_bit(
        pid: str, tier: int, kernels: dict[str, ModuleType]) -> None:
    """Both tiers: the first runs the shared kernel on the patch's functions through
    pointers, the second has every function compiled for the patch."""
    mod = generated(pid, kernels, tier)
    assert codegen.tier_of(mod) == tier
    T = float(PATCHES[pid].run.get("until", 10.0)) * 0.2
    ends = [T * 0.137, T * 0.5, T]
    change = _pot_change(pid)
    ref = Machine(PATCHES[pid], kernel="interpreter")
    gen = Machine(PATCHES[pid], kernel=mod)
    assert ref.sim.kernel is K and gen.sim.kernel is mod
    n_ev = _same(_run(ref, ends, change), _run(gen, ends, change))
    assert ref.sim.stats == gen.sim.stats
    assert ref.lamps == gen.lamps and ref.relays == gen.relays
    assert np.array_equal(ref.sim.signals(), gen.sim.signals())
    assert ref.sim.stats["steps"] > 10
    EVENTS[pid] = n_ev


LAMP_OUT_AND_BACK = """
[patch]
title = "An oscillator whose summer leaves the linear range and comes back, cycle after cycle"
[elements.I1]
type = "integrator"
inputs = [{ from = "I2", gain = 2.205 }]
ic = 46.21
[elements.S1]
type = "summer"
inputs = ["I1"]
[elements.I2]
type = "integrator"
inputs = [{ from = "S1", gain = 0.456 }]
ic = 0.0
[elements.X2]
type = "summer"
inputs = [{ from = "I1", gain = 0.647 }, { from = "I2", gain = 9.699 }]
"""


def test_a_lamp_that_goes_out_inside_a_step_gives_the_interpreters_events() -> None:
    """X2 swings past +50 V and -50 V each cycle.  A lamp's crossing keeps the step, so
    when X2 comes back inside the range its other guard turns active inside the step,
    and its crossing is located from the value the step began with: both kernels must
    hold that guard's value while it is inactive (the interpreter held 0, and 7 of the
    run's 38 event times differed from the generated kernels' by up to 7e-15 s)."""
    from beac.engine.patch import loads_patch

    patch = loads_patch(LAMP_OUT_AND_BACK)
    ref = Machine(patch, kernel="interpreter")
    a = [ref.run_until(30.0)]
    assert sum(e.kind == "overload_end" for e in a[0].events) >= 6
    for tier in (codegen.QUICK, codegen.FULL):
        gen = Machine(patch, kernel=codegen.load(compile_patch(patch), tier))
        _same(a, [gen.run_until(30.0)])
        assert ref.sim.stats == gen.sim.stats


GUARD_KINDS = {getattr(K, name): name for name in (
    "G_AMP_HI", "G_AMP_LO", "G_LAMP_HI", "G_LAMP_LO", "G_INT_HI", "G_INT_LO", "G_INT_REL",
    "G_CMP", "G_QX", "G_QY", "G_FG_LO", "G_FG_HI", "G_DIV", "G_WATCH")}
PROBED: dict[str, int] = {}


@pytest.mark.parametrize("pid", sorted(PATCHES))
def test_a_probe_gives_every_active_guard_the_interpreters_value(
        pid: str, kernels: dict[str, ModuleType]) -> None:
    """Root location probes one guard at a time.  The generated ``_guard_at`` evaluates
    the whole network and reads the guard's value from a table of the guards' terms (a
    guard on a state interpolates that state alone); the interpreter's interpolates every
    state, evaluates the guard's cone and reads the guard and op tables.  On the
    dense segments of a run, as patched and with every hardware error on (which makes the
    multipliers' quadrant guards active), each guard active there has the same value
    through both, bit for bit: location probes no other."""
    mod = generated(pid, kernels)
    net = compile_patch(PATCHES[pid])
    n, n_g = net.n_states, len(net.guards)
    T = float(PATCHES[pid].run.get("until", 10.0)) * 0.2
    for first in ({}, {"errors": "on"}):
        m = Machine(PATCHES[pid], assignments=first, kernel="interpreter")
        for k in range(1, 13):
            m.run_until(T * k / 12)
            b = m.sim.b
            if b.is_[K.I_SEG_OK] != 1:
                continue
            t0, h = float(b.fs[K.F_SEG_T0]), float(b.fs[K.F_SEG_H])
            for x in (0.37, 0.81):
                tq = t0 + x * h
                bufs = [(np.zeros(n), np.zeros(net.n_signals), np.zeros(net.n_signals),
                         np.zeros(len(net.ops)), np.zeros(n), np.zeros(n), np.zeros(n_g),
                         np.zeros(n_g, np.int64)) for _ in range(2)]
                signs = bufs[0][-1]         # the interpreter's: 0 for an inactive guard
                for j in range(n_g):
                    got = [leaf(kern, "_guard_at", tq, j, net.guards, net.ops, net.args,
                                net.seq, m.sim.p, t0, h, b.seg_y0, b.seg_F, b.seg_modes,
                                b.seg_relays, b.lamp_on, *buf)
                           for kern, buf in zip((K, mod), bufs, strict=True)]
                    if signs[j] == 0:               # inactive there: never probed
                        continue
                    assert got[0] == got[1], (pid, first, j, got)
                    kind = GUARD_KINDS[int(net.guards[j, 0])]
                    PROBED[kind] = PROBED.get(kind, 0) + 1


def test_the_probes_covered_every_kind_of_guard() -> None:
    if not PROBED:
        pytest.fail("run the whole module: the probes of every patch come first")
    kinds = {GUARD_KINDS[int(kd)] for p in PATCHES.values()
             for kd in compile_patch(p).guards[:, 0].tolist()}
    assert kinds <= set(PROBED), f"never active where probed: {sorted(kinds - set(PROBED))}"


def test_the_comparison_covered_switchings() -> None:
    """The runs above went through events (limiters, relays, comparators, lamps) in most
    patches, so event location and resolution were compared, not only smooth steps."""
    if len(EVENTS) < len(PATCHES):
        pytest.fail("run the whole module: the comparison of every patch comes first")
    assert sum(n > 0 for n in EVENTS.values()) >= len(PATCHES) - 3
    assert sum(EVENTS.values()) > 500


@pytest.mark.parametrize("pid", ["pescara", "fig16_diesel", "fix1_funcgen_gas_spring",
                                 "fig25_relay_driver"])
def test_hardware_errors_and_unclipped_runs_agree(pid: str,
                                                  kernels: dict[str, ModuleType]) -> None:
    """Hardware errors, the unclipped mode and a switch of them mid-run change only the
    parameter vector: the same generated code runs them, with the interpreter's numbers."""
    mod = generated(pid, kernels)
    T = float(PATCHES[pid].run.get("until", 10.0)) * 0.1
    ends = [T * 0.3, T]
    for first, change in (({"errors": "on"}, {"errors": "off"}),
                          ({"unclipped": "on"}, {"unclipped": "off"})):
        ref = Machine(PATCHES[pid], assignments=first, kernel="interpreter")
        gen = Machine(PATCHES[pid], assignments=first, kernel=mod)
        _same(_run(ref, ends, change), _run(gen, ends, change))
        assert ref.sim.stats == gen.sim.stats


def test_one_compiled_kernel_serves_every_setting_of_a_structure(
        kernels: dict[str, ModuleType]) -> None:
    """The cache key is the structure: other settings give the same key and module, and
    a patch of another structure another one."""
    a = compile_patch(PATCHES["pescara"])
    b = compile_patch(PATCHES["pescara"])
    b.build_params(Machine(PATCHES["pescara"], assignments={"errors": "on"},
                           network=b).settings)
    assert codegen.structure_key(a) == codegen.structure_key(b)
    assert codegen.structure_key(a) != codegen.structure_key(compile_patch(PATCHES["pescara_fix1"]))
    mod = generated("pescara", kernels)
    assert codegen.load(b) is mod
    # nothing on a session's path compiles: advance has the one specialisation warm()
    # made, and the rest runs on the interpreter
    m = Machine(PATCHES["pescara"], kernel=mod)
    m.run_for(1.0)
    m.sim.signals()
    m.assign({"errors": "on"})
    m.run_for(1.0)
    assert len(mod.advance.signatures) == 1
    for fn in (mod.init_modes, mod.initial_step, mod.state_at, mod.signals):
        assert fn.signatures == [], fn


def test_a_session_runs_on_the_interpreter_until_its_kernel_is_ready(
        monkeypatch: pytest.MonkeyPatch, kernels: dict[str, ModuleType]) -> None:
    """A compile still under way never holds a run up: the chunks before it is ready run
    on the interpreter, the ones after on the generated kernel, and the whole run is the
    interpreter's bit for bit."""
    pid = "fig23_friction"
    mod = generated(pid, kernels)
    gate = threading.Event()
    fut: Future[ModuleType] = Future()

    def slow_build() -> None:
        gate.wait(30)
        fut.set_result(mod)

    monkeypatch.setattr(codegen, "loaded", lambda net: None)
    monkeypatch.setattr(codegen, "request", lambda net: fut)
    threading.Thread(target=slow_build, daemon=True).start()
    m = Machine(PATCHES[pid], kernel="generated")
    ref = Machine(PATCHES[pid], kernel="interpreter")
    ends = [0.4, 0.9, 1.7, 2.5, 3.3]
    seen = []
    a, b = [], []
    for k, t in enumerate(ends):
        if k == 2:
            gate.set()
            deadline = time.monotonic() + 30
            while not fut.done() and time.monotonic() < deadline:
                time.sleep(0.01)
        t0 = time.perf_counter()
        a.append(m.run_until(t))
        seen.append((m.sim.kernel_name, time.perf_counter() - t0))
        b.append(ref.run_until(t))
    assert [s for s, _ in seen] == ["compiling", "compiling", "generated", "generated",
                                    "generated"]
    assert m.sim.kernel is mod
    _same(b, a)
    assert ref.sim.stats == m.sim.stats


def test_a_failed_compile_leaves_the_interpreter(monkeypatch: pytest.MonkeyPatch) -> None:
    fut: Future[ModuleType] = Future()
    fut.set_exception(RuntimeError("no compiler"))
    monkeypatch.setattr(codegen, "loaded", lambda net: None)
    monkeypatch.setattr(codegen, "request", lambda net: fut)
    m = Machine(PATCHES["fig06_mass_spring"], kernel="generated")
    ref = Machine(PATCHES["fig06_mass_spring"], kernel="interpreter")
    _same([ref.run_until(1.0)], [m.run_until(1.0)])
    assert m.sim.kernel is K and m.sim.kernel_name == "interpreter"


def test_the_kernel_choice_is_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(codegen.KERNEL_ENV, "interpreter")
    assert Machine(PATCHES["fig06_mass_spring"]).sim.kernel is K
    monkeypatch.setenv(codegen.KERNEL_ENV, "fast")
    with pytest.raises(ValueError, match="BEAC_KERNEL"):
        Machine(PATCHES["fig06_mass_spring"])
    with pytest.raises(ValueError, match="kernel must be one of interpreter, generated"):
        Simulation(compile_patch(PATCHES["fig06_mass_spring"]), np.zeros(0), kernel="jit")


def test_a_network_too_large_to_write_out_stays_on_the_interpreter(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(codegen, "MAX_SEQUENCE", 3)
    net = compile_patch(PATCHES["fig06_mass_spring"])
    assert codegen.request(net) is None
    with pytest.raises(ValueError, match="too large for a generated kernel"):
        codegen.load(net)
    m = Machine(PATCHES["fig06_mass_spring"], network=net, kernel="generated")
    m.run_for(0.5)
    assert m.sim.kernel_name == "interpreter"


def test_the_cache_directory_follows_the_environment(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv(codegen.CACHE_ENV, str(tmp_path / "k"))
    assert codegen.cache_dir() == tmp_path / "k" and (tmp_path / "k").is_dir()
    (tmp_path / "file").write_text("")
    monkeypatch.setenv(codegen.CACHE_ENV, str(tmp_path / "file" / "sub"))
    with pytest.raises(OSError, match="BEAC_KERNEL_CACHE"):
        codegen.cache_dir()


def test_machine_with_assignments_matches_reset_then_assign() -> None:
    """``Machine(patch, assignments=...)`` is the machine that was built in RESET and then
    assigned (the settings reach the initial conditions), built once."""
    items = {"fuel_energy": "40000 ft*lbf", "P1": 0.5, "errors": "on"}
    one = Machine("pescara", assignments=items, kernel="interpreter")
    two = Machine("pescara", mode="RESET", kernel="interpreter")
    two.assign(items)
    two.set_mode("OPERATE")
    assert one.settings == two.settings
    assert np.array_equal(one.sim.p, two.sim.p)
    _same([two.run_for(2.0)], [one.run_for(2.0)])
    with pytest.raises(SettingError, match="is not a pot, parameter or hardware error"):
        Machine("pescara", assignments={"nope": 1})
    with pytest.raises(SettingError, match="mode must be one of"):
        Machine("pescara", mode="RUN")


def test_a_request_builds_the_kernel_in_the_background(
        monkeypatch: pytest.MonkeyPatch, kernels: dict[str, ModuleType]) -> None:
    """The real path, in a process that has no kernel of the structure and none compiled
    on disk: ``request`` builds the first tier on a worker thread, once per structure,
    then the second; a machine made meanwhile runs on the interpreter, then the first
    tier, then the second, each from a chunk's boundary, and gives the interpreter's
    numbers throughout."""
    pid = "fig09_isentropic"
    net = compile_patch(PATCHES[pid])
    for tier in (codegen.QUICK, codegen.FULL):
        monkeypatch.delitem(codegen._loaded, codegen.module_name(net, tier), raising=False)
        monkeypatch.delitem(codegen._futures, (codegen.structure_key(net), tier),
                            raising=False)
    real_on_disk = codegen.on_disk
    monkeypatch.setattr(codegen, "on_disk", lambda net, tier=codegen.FULL: False)
    gate = threading.Event()
    real_build = codegen._build
    monkeypatch.setattr(codegen, "_build", lambda net, tier: (
        gate.wait(60) if tier == codegen.FULL else None, real_build(net, tier))[1])
    m = Machine(PATCHES[pid], kernel="generated")
    ref = Machine(PATCHES[pid], kernel="interpreter")
    assert m.sim.kernel_name == "compiling"
    quick = codegen.request(net)
    assert quick is not None and codegen.request(compile_patch(PATCHES[pid])) is quick
    first = quick.result(timeout=900)
    assert codegen.tier_of(first) == codegen.QUICK and codegen.loaded(net) is first
    _same([ref.run_for(1.0)], [m.run_for(1.0)])               # adopts the first tier after
    assert m.sim.kernel is first and m.sim.kernel_name == "generated"
    full = codegen.request(net)
    assert full is not None and full is not quick and not full.done()
    _same([ref.run_for(1.0)], [m.run_for(1.0)])               # still the first tier
    assert m.sim.kernel is first
    gate.set()
    second = full.result(timeout=900)
    assert codegen.tier_of(second) == codegen.FULL and codegen.loaded(net) is second
    assert real_on_disk(net, codegen.FULL) and real_on_disk(net, codegen.QUICK)
    _same([ref.run_for(1.0)], [m.run_for(1.0)])
    assert m.sim.kernel is second and m.sim._pending is None
    assert codegen.request(net) is None                        # nothing better to build
    fresh = Machine(PATCHES[pid], kernel="generated")
    assert fresh.sim.kernel is second and fresh.sim._pending is None


def test_the_kernel_cache_keeps_the_most_recently_used(tmp_path, monkeypatch) -> None:
    """Writing a new kernel past ``MAX_CACHED`` removes the least recently used one with its
    numba cache files; a kernel loaded since (its marker touched) and the new one stay.  The
    module of a patch's functions, which its two tiers import, goes with the last of them."""
    monkeypatch.setenv(codegen.CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(codegen, "MAX_CACHED", 2)
    monkeypatch.setattr(codegen, "_loaded", {})    # none loaded here (the suite loads them)
    nets = [compile_patch(PATCHES[pid]) for pid in
            ("fig06_mass_spring", "fig25_relay_driver", "fig09_isentropic")]
    first, second = codegen.module_path(nets[0]), codegen.module_path(nets[1])
    for k, path in enumerate((first, second)):
        (tmp_path / "__pycache__").mkdir(exist_ok=True)
        (tmp_path / "__pycache__" / f"{path.stem}.advance-1.py311.nbi").write_text("")
        codegen._marker(path).write_text("ok\n")
        os.utime(codegen._marker(path), (1000.0 + k, 1000.0 + k))
    os.utime(codegen._marker(first), (2000.0, 2000.0))     # the first was used last
    third = codegen.module_path(nets[2])
    assert first.exists() and third.exists() and not second.exists()
    assert not codegen._marker(second).exists()
    assert [f.name for f in (tmp_path / "__pycache__").iterdir()] == \
        [f"{first.stem}.advance-1.py311.nbi"]
    # the module of the patch's functions goes with the last of its tiers: the second's
    # went with it; the first's stays while its first tier does (written now, it is the
    # most recent, and the first's second tier the least)
    def leaves() -> list[str]:
        return sorted(f.name for f in tmp_path.glob(f"{codegen.LEAVES_PREFIX}*.py"))

    assert leaves() == sorted(f"{codegen.leaves_name(n)}.py" for n in (nets[0], nets[2]))
    quick = codegen.module_path(nets[0], codegen.QUICK)
    assert quick.exists() and third.exists() and not first.exists()
    assert leaves() == sorted(f"{codegen.leaves_name(n)}.py" for n in (nets[0], nets[2]))


def test_the_second_tier_compiles_none_of_the_patchs_large_functions_again(
        tmp_path, monkeypatch) -> None:
    """Compiled after the first tier, as ``request`` builds them, the second loads the
    patch's large functions (``codegen.IMPORTED_LEAVES``) from the first tier's cache: each
    of the patch's functions has the one compiled version the first tier made, and the
    second tier's own cache holds none of them.  (A call that typed one of them otherwise,
    as numba types a constant argument as a literal, would compile it a second time.)"""
    monkeypatch.setenv(codegen.CACHE_ENV, str(tmp_path))
    net = compile_patch(PATCHES["fig06_mass_spring"])
    cache, name = tmp_path / "__pycache__", codegen.leaves_name(net)

    def compiled() -> list[tuple[str, str]]:
        # numba's files: <module>.<function>-<line>.py311.<version>.nbc
        return sorted((f.name[len(name) + 1:].split("-")[0], f.name.split(".")[-2])
                      for f in cache.glob(f"{name}.*.nbc"))

    codegen.compile_in_subprocess(codegen.module_path(net, codegen.QUICK))
    first = compiled()
    assert first == sorted((f, "1") for f in {leaf.name for leaf in codegen.LEAVES}
                           | {"evaluate_dy"})
    codegen.compile_in_subprocess(codegen.module_path(net, codegen.FULL))
    assert compiled() == first
    own = {f.name.split(".")[1].split("-")[0]
           for f in cache.glob(f"{codegen.module_name(net)}.*.nbi")}
    assert "advance" in own and not own & set(codegen.IMPORTED_LEAVES)


def test_processes_that_ask_for_one_kernel_compile_it_once(tmp_path, monkeypatch) -> None:
    """Two loaders of a kernel not yet compiled (a sweep's workers starting together): the
    second waits on the first's lock, finds the compiled marker, and does not compile."""
    monkeypatch.setenv(codegen.CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(codegen, "_loaded", {})    # none loaded here (the suite loads them)
    calls: list[float] = []

    def compile_slowly(path):
        calls.append(time.perf_counter())
        time.sleep(0.5)
        codegen._marker(path).write_text("ok\n")
        return 0.5

    monkeypatch.setattr(codegen, "compile_in_subprocess", compile_slowly)
    monkeypatch.setattr(codegen, "_import", lambda path: path.stem)
    net = compile_patch(PATCHES["fig06_mass_spring"])
    got: list[object] = []
    threads = [threading.Thread(target=lambda: got.append(codegen.load(net))) for _ in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(10)
    assert len(calls) == 1 and got == [codegen.module_name(net)] * 2


def test_a_stage_that_is_not_finite_is_rejected_by_both(kernels: dict[str, ModuleType]) -> None:
    """The generated step leaves out the terms of zero weight; a stage that is not finite
    must still make the step's end and its error not finite, as the interpreter's loops
    over every term do (``0 * inf`` is NaN), so both reject that step."""
    mod = generated("pescara", kernels)
    n = compile_patch(PATCHES["pescara"]).n_states
    rng = np.random.default_rng(3)
    stages = rng.normal(size=(K.N_STAGES_EXT, n))
    y = rng.normal(size=n)
    ends = [np.zeros(n), np.zeros(n)]
    kerns = (K, mod)
    # finite stages: the same end and error, bit for bit
    assert all(leaf(k, "_combine", y, 0.01, K.DOP_B, stages, e)
               for k, e in zip(kerns, ends, strict=True))
    assert np.array_equal(ends[0], ends[1])
    errs = [leaf(k, "_error", y, ends[0], stages, K.DOP_E3, K.DOP_E5, 1e-6, 1e-6)
            for k in kerns]
    assert errs[0] == errs[1]
    # a stage of zero weight in the end (B[1]) and one in the error (E[12]) not finite
    assert K.DOP_B[1] == 0.0 and K.DOP_E5[K.N_STAGES] == 0.0 == K.DOP_E3[K.N_STAGES]
    bad = stages.copy()
    bad[1, 0] = np.inf
    assert not any(leaf(k, "_combine", y, 0.01, K.DOP_B, bad, e)
                   for k, e in zip(kerns, ends, strict=True))
    bad = stages.copy()
    bad[K.N_STAGES, n - 1] = np.nan
    for k in kerns:
        assert all(np.isnan(leaf(k, "_error", y, ends[0], bad, K.DOP_E3, K.DOP_E5, 1e-6,
                                 1e-6)))


def test_a_kernel_of_another_generator_is_not_loaded(monkeypatch: pytest.MonkeyPatch) -> None:
    """The cache key covers the generator's source as well as the kernel's, so a cached
    kernel written by another version of either is not taken for this one's."""
    key = codegen.structure_key(compile_patch(PATCHES["fig06_mass_spring"]))
    assert hashlib.sha256(codegen._KERNEL_SOURCE.encode()).digest() != codegen._SOURCES_DIGEST
    monkeypatch.setattr(codegen, "_SOURCES_DIGEST", hashlib.sha256(b"another").digest())
    assert codegen.structure_key(compile_patch(PATCHES["fig06_mass_spring"])) != key


def test_the_shared_functions_call_nothing_the_generated_module_defines(
        kernels: dict[str, ModuleType]) -> None:
    """A generated module imports the functions of ``codegen.SHARED`` from the interpreter
    rather than compiling copies: there they are the interpreter's own objects, and none
    of them calls a function the module defines for itself (it would run the
    interpreter's instead, unseen by the bit-for-bit comparison when they agree)."""
    mod = generated("fig06_mass_spring", kernels)
    mine = (mod.__name__, codegen.leaves_name(compile_patch(PATCHES["fig06_mass_spring"])))
    own = {name for name, obj in vars(mod).items()
           if hasattr(obj, "py_func") and obj.py_func.__module__ in mine}
    assert {"evaluate", "scan", "_stages", "_resolve", "advance"} <= own
    # the large functions of the patch are the first tier's, loaded from its cache
    assert {name for name in own if vars(mod)[name].py_func.__module__ == mine[1]} == \
        set(codegen.IMPORTED_LEAVES)
    for name in codegen.SHARED:
        assert getattr(mod, name) is getattr(K, name)
        assert name not in own
        called = set(getattr(K, name).py_func.__code__.co_names)
        assert not called & own, f"{name} calls {sorted(called & own)}"
    for name in {"fire", "guards"}:   # the module's own functions reach the shared ones
        assert any(name in getattr(mod, f).py_func.__code__.co_names for f in own)


@pytest.mark.parametrize("compiled_on_disk", [True, False])
def test_a_sweep_worker_loads_a_kernel_compiled_on_disk_before_its_first_point(
        compiled_on_disk: bool, monkeypatch: pytest.MonkeyPatch,
        kernels: dict[str, ModuleType]) -> None:
    """A worker that has not loaded the patch's kernel loads it before a batch's first
    point when it is compiled on disk (a load, not a compile); otherwise the points start
    on the interpreter and the kernel is built in the background, as for a session."""
    from beac.jobs import points

    pid = "fig09_isentropic"
    generated(pid, kernels)                              # compiled into the cache
    patch, net = points.compiled(pid, None)
    for tier in (codegen.QUICK, codegen.FULL):                      # a fresh worker
        monkeypatch.delitem(codegen._loaded, codegen.module_name(net, tier), raising=False)
    if not compiled_on_disk:
        monkeypatch.setattr(codegen, "on_disk", lambda net, tier=codegen.FULL: False)
    requested: list[object] = []
    monkeypatch.setattr(codegen, "request", lambda net: requested.append(net))
    monkeypatch.setenv(codegen.KERNEL_ENV, "generated")
    out = points.run_batch({"patch": pid, "until": 2.0, "points": [(0, {}), (1, {})]})
    assert [st for _, st, _ in out] == ["done", "done"]
    if compiled_on_disk:
        assert codegen.tier_of(codegen.loaded(net)) == codegen.FULL and not requested
    else:
        assert codegen.loaded(net) is None and len(requested) == 2
    ref = points.run_point(patch, net, {}, 2.0)
    assert out[0][2]["metrics"] == ref["metrics"]       # the same numbers either way


def test_a_worker_preloads_the_kernels_used_last(monkeypatch: pytest.MonkeyPatch,
                                                 kernels: dict[str, ModuleType]) -> None:
    """A starting worker loads the most recently used compiled kernels (a marker's time is
    a kernel's last use), never one that is not compiled (that would compile it there)."""
    nets = {pid: compile_patch(PATCHES[pid]) for pid in ("fig09_isentropic", "fig23_friction")}
    for pid in nets:
        generated(pid, kernels)
    d = codegen.cache_dir()
    now = time.time()
    for k, pid in enumerate(("fig23_friction", "fig09_isentropic")):    # isentropic last
        marker = d / f"{codegen.module_name(nets[pid])}.ok"
        os.utime(marker, (now + 10 + k, now + 10 + k))
    stray = d / "beac_kernel_000000000000000000000000.py"   # written, never compiled
    # importing it would end the test run (preload skips a kernel that fails to load)
    stray.write_text("raise SystemExit('a kernel never compiled was imported')\n",
                     encoding="utf-8")
    os.utime(stray, (now + 20, now + 20))
    try:
        for net in nets.values():                                       # a fresh worker
            for tier in (codegen.QUICK, codegen.FULL):
                monkeypatch.delitem(codegen._loaded, codegen.module_name(net, tier),
                                    raising=False)
        assert codegen.preload(1) == [codegen.module_name(nets["fig09_isentropic"])]
        assert codegen.loaded(nets["fig23_friction"]) is None
        assert codegen.preload(2) == [codegen.module_name(n) for n in
                                      (nets["fig09_isentropic"], nets["fig23_friction"])]
        assert codegen.loaded(nets["fig23_friction"]) is not None
    finally:
        stray.unlink()
    # the preloaded kernel gives the interpreter's numbers
    m = Machine(PATCHES["fig23_friction"], kernel=codegen.loaded(nets["fig23_friction"]))
    ref = Machine(PATCHES["fig23_friction"], kernel="interpreter")
    assert _same(_run(m, [1.0, 2.0]), _run(ref, [1.0, 2.0])) > 0


def test_a_worker_warms_the_patches_of_the_kernels_it_preloads(
        monkeypatch: pytest.MonkeyPatch, kernels: dict[str, ModuleType]) -> None:
    """A preloaded kernel names the patch it was generated from; the worker compiles that
    patch and runs it briefly, so a sweep's first batch finds both ready.  A kernel whose
    patch is not in the library (an inline patch's, or one since removed) is skipped."""
    from beac.jobs import points

    pid = "fig09_isentropic"
    generated(pid, kernels)
    name = codegen.module_name(compile_patch(PATCHES[pid]))
    assert codegen.patch_of(name) == pid
    gone = "beac_kernel_ffffffffffffffffffffffff"
    monkeypatch.setitem(codegen._loaded, gone, ModuleType(gone))
    codegen._loaded[gone].PATCH_ID = "no_such_patch"            # type: ignore[attr-defined]
    monkeypatch.setattr(codegen, "preload", lambda limit: [gone, name])
    ran: list[tuple[str, float]] = []
    real = points.run_lanes
    monkeypatch.setattr(points, "run_lanes", lambda patch, net, a, until, **kw: (
        ran.append((patch.id, until)), real(patch, net, a, until, **kw))[1])
    monkeypatch.setenv(codegen.KERNEL_ENV, "generated")
    points.warm()
    assert ran == [("fig06_mass_spring", 0.1), (pid, points.WARM_RUN_S)]
    # and the kernel's lanes entry, which the worker's points run on, is loaded
    assert codegen.loaded(compile_patch(PATCHES[pid])).advance_lanes.signatures


@pytest.mark.parametrize("tier", [codegen.QUICK, codegen.FULL], ids=["first", "second"])
def test_lanes_on_a_generated_kernel_give_the_interpreters_single_runs(
        tier: int, kernels: dict[str, ModuleType]) -> None:
    """The second tier has its own ``advance_lanes`` (its ``advance`` on each lane); the
    first has none, and its lanes run one call each: both give, lane by lane, the
    interpreter's single runs bit for bit."""
    from beac.engine.integrate import Lanes

    mod = generated("fig25_relay_driver", kernels, tier)
    assert hasattr(mod, "advance_lanes") == (tier == codegen.FULL)
    settings = [{}, {"eps": "4 V"}, {"eps": "7 V"}]
    ref = [_run(Machine(PATCHES["fig25_relay_driver"], assignments=a, kernel="interpreter"),
                [2.5, 6.0]) for a in settings]
    net = compile_patch(PATCHES["fig25_relay_driver"])
    ms = [Machine(PATCHES["fig25_relay_driver"], assignments=a, kernel=mod, network=net)
          for a in settings]
    lanes = Lanes([m.sim for m in ms])
    got = [lanes.advance(2.5), lanes.advance(6.0)]
    assert sum(_same([g[k] for g in got], r) for k, r in enumerate(ref)) > 20


@pytest.mark.parametrize("choice", ["generated", "interpreter"])
def test_a_sweep_worker_preloads_kernels_only_with_the_generated_kernel(
        choice: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from beac.jobs import points

    calls: list[int] = []
    monkeypatch.setattr(codegen, "preload", lambda limit: calls.append(limit) or [])
    monkeypatch.setenv(codegen.KERNEL_ENV, choice)
    points.warm()
    assert calls == ([points.PRELOAD] if choice == "generated" else [])


def test_compiles_past_the_waiting_ones_are_declined(monkeypatch: pytest.MonkeyPatch) -> None:
    """While one compile runs and ``MAX_WAITING`` wait, a request for yet another structure
    is declined (its simulation stays on the interpreter); once the queue has room, the
    same structure is taken."""
    import threading
    ids = ["fig06_mass_spring", "fig09_isentropic", "fig11_artificial_stroke",
           "fig16_diesel", "fig18_compressor"]
    nets = [compile_patch(PATCHES[i]) for i in ids]
    assert len({codegen.structure_key(n) for n in nets}) == len(nets)
    started, release = threading.Event(), threading.Event()

    def build(net, tier):  # noqa: ANN001, ANN202 - stands in for a compile of seconds
        started.set()
        release.wait(30)
        raise RuntimeError("not compiled in this test")
    monkeypatch.setattr(codegen, "_build", build)
    monkeypatch.setattr(codegen, "loaded", lambda net: None)      # none built yet
    monkeypatch.setattr(codegen, "on_disk", lambda net, tier=codegen.FULL: False)
    keys = [(codegen.structure_key(n), t) for n in nets for t in (codegen.QUICK, codegen.FULL)]
    saved = {k: codegen._futures.pop(k) for k in keys if k in codegen._futures}
    try:
        running = codegen.request(nets[0])
        assert running is not None and started.wait(10)       # taken off the queue
        waiting = [codegen.request(n) for n in nets[1:1 + codegen.MAX_WAITING]]
        assert all(f is not None for f in waiting)
        late = nets[1 + codegen.MAX_WAITING]
        assert codegen.request(late) is None
        assert Machine(late.patch, kernel="generated").sim.kernel_name == "interpreter"
        release.set()
        for f in [running, *waiting]:
            assert isinstance(f.exception(timeout=10), RuntimeError)
        again = codegen.request(late)
        assert again is not None
        assert isinstance(again.exception(timeout=10), RuntimeError)
    finally:
        release.set()
        for k in keys:
            codegen._futures.pop(k, None)
        codegen._futures.update(saved)


def test_the_first_tier_compiles_the_shared_kernel_once_for_every_patch(
        kernels: dict[str, ModuleType]) -> None:
    """Two patches' first tiers run one shared module, whose ``advance`` is compiled for
    one type of the tuple of functions: the second patch compiled its own functions only."""
    a = generated("fig06_mass_spring", kernels, codegen.QUICK)
    b = generated("fig23_friction", kernels, codegen.QUICK)
    assert a._S is b._S and a.FX is not b.FX
    assert len(a._S.advance.signatures) == 1
    assert a.__name__ == codegen.module_name(compile_patch(PATCHES["fig06_mass_spring"]),
                                             codegen.QUICK)


def test_the_shared_kernel_imports_nothing_that_calls_a_patchs_function(
        kernels: dict[str, ModuleType]) -> None:
    """The shared kernel defines every function on ``advance``'s path that calls one of
    the patch's functions (each through ``fx``), and imports the rest from the
    interpreter: an imported one that called ``evaluate`` would run the interpreter's,
    unseen by the bit-for-bit comparison, since the two agree."""
    shared = generated("fig06_mass_spring", kernels, codegen.QUICK)._S
    leaves = {leaf.name for leaf in codegen.LEAVES}
    imported = {name for name, obj in vars(shared).items()
                if hasattr(obj, "py_func") and obj is getattr(K, name, None)}
    own = {name for name, obj in vars(shared).items()
           if hasattr(obj, "py_func") and obj.py_func.__module__ == shared.__name__}
    assert {"advance", "_resolve", "_try_step", "_sample", "_samples", "locate"} <= own
    assert {"fire", "guards", "interp", "scratch"} <= imported
    for name in imported:
        called = set(getattr(K, name).py_func.__code__.co_names)
        assert not called & (leaves | own), f"{name} calls {sorted(called & (leaves | own))}"
    for name in own:
        called = set(getattr(shared, name).py_func.__code__.co_names)
        assert not called & leaves, f"{name} calls {sorted(called & leaves)} by name"


def test_a_leaf_may_not_read_a_parameter_its_call_leaves_out(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The shared kernel's calls pass only the parameters ``codegen.LEAVES`` marks as read;
    a generated function that reads one left out is refused when the module is written."""
    leaves = list(codegen.LEAVES)
    k = next(i for i, leaf in enumerate(leaves) if leaf.name == "_combine")
    leaves[k] = leaves[k]._replace(params=leaves[k].params.replace("ynew:F1", "-ynew:F1"))
    monkeypatch.setattr(codegen, "LEAVES", tuple(leaves))
    for source in (codegen.leaves_source, codegen.full_source):  # (each writes a _combine)
        with pytest.raises(AssertionError, match=r"_combine reads \['ynew'\]"):
            source(compile_patch(PATCHES["fig06_mass_spring"]))
