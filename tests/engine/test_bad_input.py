"""Every class of bad input gets an error that names the field to fix."""

from __future__ import annotations

import pytest

from beac.analysis.runs import run_patch
from beac.engine.compile import compile_patch
from beac.engine.errors import BeacError, PatchError, SettingError
from beac.engine.integrate import SolverOptions
from beac.engine.machine import Machine
from beac.engine.patch import PATCH_DIR, loads_patch

GOOD = '''[patch]
title = "t"
[parameters]
g = "2 ft/s**2"
[scale]
alpha_x = "0.1 ft/V"
[pots]
P1 = { setting = "0.5" }
[elements.A1]
type = "integrator"
inputs = [{ from = "A2", pot = "P1" }]
ic = 1
[elements.A2]
type = "summer"
inputs = ["A1"]
'''


def load(text: str):
    return compile_patch(loads_patch(text, source="bad.toml", base=PATCH_DIR))


def test_the_reference_patch_is_good() -> None:
    assert load(GOOD).n_states == 1


@pytest.mark.parametrize("text, field, words", [
    ("[patch\ntitle = 'x'", None, "not valid TOML"),
    (GOOD.replace('type = "summer"', 'type = "amplifyer"'), "type", "unknown element type"),
    (GOOD.replace('inputs = ["A1"]', 'inputs = ["A9"]'), "inputs[0].from", "unknown signal 'A9'"),
    (GOOD.replace('inputs = ["A1"]', 'inputs = ["$x"]'), "inputs[0].from", "not bound"),
    (GOOD.replace('inputs = ["A1"]', 'inputs = []'), "inputs", "non-empty list"),
    (GOOD.replace('setting = "0.5"', 'setting = "1.7"'), "pots.P1", "outside 0..1"),
    (GOOD.replace('setting = "0.5"', 'setting = "g"'), "pots.P1", "dimensionless"),
    (GOOD.replace('ic = 1', 'ic = nan'), "ic", "not finite"),
    (GOOD.replace('ic = 1', 'ic = inf'), "ic", "not finite"),
    (GOOD.replace('"2 ft/s**2"', '"2 zorks/s"'), "g", "unknown unit"),
    (GOOD.replace('setting = "0.5"', 'setting = "__import__(\'os\').getcwd()"'), "pots.P1",
     "not allowed"),
    (GOOD.replace('setting = "0.5"', 'setting = "g.__class__"'), "pots.P1", "not allowed"),
    (GOOD.replace('setting = "0.5"', 'setting = "(lambda: 1)()"'), "pots.P1", "not allowed"),
    (GOOD.replace('setting = "0.5"', 'setting = "2**2**2**2**2"'), "pots.P1", "exponent"),
    (GOOD.replace('setting = "0.5"', 'setting = "zz/2"'), "pots.P1", "unknown name 'zz'"),
    (GOOD.replace('ic = 1', 'ic = 1\nbias = 3'), "bias", "unknown key 'bias'"),
    (GOOD.replace('pot = "P1"', 'pot = "P7"'), "inputs[0].pot", "unknown pot 'P7'"),
    (GOOD + '[errors.A2]\ndrift = 1.0\n', "errors.A2.drift", "no hardware error 'drift'"),
    (GOOD + '[errors.A1]\noffset = 1.0\n', "errors.A1.offset",
     "an integrator has no hardware error 'offset' (it has: drift)"),
    (GOOD.replace('ic = 1', 'ic = "5 s"'), "ic",
     "a number with a unit is a parameter: write it in [parameters]"),
    (GOOD.replace('ic = 1', 'ic = "2*(5 V)"'), "ic",
     "cannot parse expression '2*(5 V)': invalid syntax (a number with a unit is a parameter"),
    # a gain of 1e308 passed every check and then overflowed the first step
    (GOOD.replace('inputs = ["A1"]', 'inputs = [{ from = "A1", gain = 1e308 }]'),
     "inputs[0].gain", "gain 1e+308 is more than 1e+06 in magnitude"),
    (GOOD.replace('inputs = ["A1"]', 'inputs = [{ from = "A1", gain = "-2e6" }]'),
     "inputs[0].gain", "gain -2e+06 is more than 1e+06 in magnitude"),
    (GOOD.replace('ic = 1', 'ic = 60'), "ic",
     "initial condition 60 V lies outside the glow tubes' clip [-51, 51] V"),
    (GOOD.replace('ic = 1', 'ic = 30\nlimit = { lo = -20, hi = 20 }'), "ic",
     "initial condition 30 V lies outside the limiter [-20, 20] V"),
    (GOOD.replace('P1 = { setting = "0.5" }', 'P1 = { setting = "0.5*gg" }')
     .replace('[scale]', 'gg2 = "1"\n[scale]'), "pots.P1",
     "unknown name 'gg' (known names: RC, V, alpha_x) in '0.5*gg'; did you mean 'gg2', a "
     "parameter the patch declares and nothing else reads?"),
])
def test_malformed_patches_name_the_field(text: str, field: str | None, words: str) -> None:
    with pytest.raises(PatchError) as exc:
        load(text)
    assert words in str(exc.value)
    assert exc.value.source == "bad.toml"
    if field is not None:
        assert exc.value.field == field


def test_an_unknown_element_names_the_element() -> None:
    with pytest.raises(PatchError) as exc:
        load(GOOD.replace('type = "summer"', 'type = "amplifyer"'))
    assert exc.value.element == "A2"
    assert "known: " in exc.value.message


@pytest.mark.parametrize("assign, field, words", [
    ({"P1": 1.5}, "P1", "outside 0..1"),
    ({"P1": -0.1}, "P1", "outside 0..1"),
    ({"P1": "nan"}, "P1", "not a finite number"),
    ({"P1": "inf"}, "P1", "not a finite number"),
    ({"P1": "abc"}, "P1", "expected a number"),
    ({"v": "2 furlong"}, "v", "needs units of"),
    ({"v": "2 zorks"}, "v", "unknown unit"),
    ({"v": "nan lbf*s/ft"}, "v", "finite"),
    ({"P99": 0.5}, "P99", "not a pot, parameter or hardware error"),
    ({"A1.gain_pn": 0.1}, "A1.gain_pn", "no hardware error 'gain_pn'"),
    ({"A1.errors": "maybe"}, "A1.errors", "expected on or off"),
])
def test_bad_settings_name_the_field(assign: dict, field: str, words: str) -> None:
    m = Machine("fig06_mass_spring")
    before = m.pot_values()
    with pytest.raises(SettingError) as exc:
        m.assign(assign)
    assert words in str(exc.value)
    assert exc.value.field == field
    assert m.pot_values() == before          # nothing changed


@pytest.mark.parametrize("kw, words", [
    ({"until": -1.0}, "must be positive"),
    ({"until": 0.0}, "must be positive"),
    ({"until": float("nan")}, "not a finite number"),
    ({"until": float("inf")}, "not a finite number"),
    ({"until": 1e12}, "more than"),
    ({"until_real": 1e12}, "more than"),
    ({"until": 1.0, "until_real": 1.0}, "not both"),
])
def test_bad_durations_are_refused_before_running(kw: dict, words: str) -> None:
    with pytest.raises(SettingError, match=words) as exc:
        run_patch("fig06_mass_spring", **kw)
    assert exc.value.field == "until"


@pytest.mark.parametrize("atol", [1e-300, 1e-20])
def test_an_atol_below_rounding_is_refused(atol: float) -> None:
    """atol is held to what double precision resolves, as rtol is, whether it comes from
    the solver's options or from a patch's own [run] (an inline patch sent to the API).
    On Fig. 6, whose ξ' starts at zero, 1e-300 raised ZeroDivisionError in the first
    step's estimate and 1e-20 halted the run at t = 0."""
    with pytest.raises(SettingError, match="atol below 1e-14 V") as exc:
        Machine("fig06_mass_spring", options=SolverOptions(rtol=1e-8, atol=atol))
    assert exc.value.field == "atol"
    patch = loads_patch(GOOD + f"[run]\natol = {atol!r}\n", source="bad.toml",
                        base=PATCH_DIR)
    with pytest.raises(SettingError, match="atol below 1e-14 V") as exc:
        Machine(patch)
    assert exc.value.field == "atol"


def test_too_many_samples_is_refused() -> None:
    with pytest.raises(SettingError, match="samples") as exc:
        run_patch("fig06_mass_spring", until=1e5, sample_dt=1e-5)
    assert exc.value.field == "sample_dt"


def test_unknown_patch_and_parts() -> None:
    with pytest.raises(PatchError, match="no patch 'nope'"):
        Machine("nope")
    with pytest.raises(BeacError, match="is a part"):
        Machine("parts/engine")
    with pytest.raises(PatchError, match="no patch"):
        Machine("../../etc/passwd")


def test_the_fast_parameter_path_equals_pint_for_every_patch() -> None:
    """After the first (pint-checked) build, parameter vectors come from plain floats in SI
    root units; they must equal pint's, for the defaults and for changed parameters."""
    import numpy as np

    from beac.engine.compile import Settings, compile_patch, parse_assignments
    from beac.engine.patch import list_patches, load_patch

    for patch in list_patches():
        net = compile_patch(patch)
        slow = net.build_params(Settings())
        assert net._pint_checked
        np.testing.assert_allclose(net.build_params(Settings()), slow, rtol=1e-13, atol=0)
    changed = {"fuel_energy": "41234.5 ft*lbf", "P_b0": "2.01 MPa", "M": "1000 kg"}
    fast_net = compile_patch(load_patch("pescara"))
    fast_net.build_params(Settings())
    s = parse_assignments(changed, fast_net)
    fresh = compile_patch(load_patch("pescara"))          # its first build is pint's
    np.testing.assert_allclose(fast_net.build_params(s), fresh.build_params(s), rtol=1e-13)
    # a value the fast path cannot vouch for still gets pint's error naming the field
    with pytest.raises(PatchError, match="P6"):
        fast_net.build_params(parse_assignments({"fuel_energy": "1e9 ft*lbf"}, fast_net))


def test_the_fast_path_s_roots_are_pint_s_conversions_to_the_bit() -> None:
    """The fast path converts a value to SI root units as its magnitude times its units'
    factor (``compile._root``): pint's own conversion of a multiplicative unit, so the
    two must agree bit for bit, for every unit of every patch and magnitudes from 1e-12
    to 1e12.  A value in an offset unit (degF) is not one the fast path can take."""
    import random

    from beac.engine.compile import Settings, _root, _roots, compile_patch
    from beac.engine.patch import list_patches
    from beac.engine.units import Q_

    units = {}
    for patch in list_patches():
        for v in compile_patch(patch).namespace(Settings()).values.values():
            if hasattr(v, "units"):
                units[str(v.units)] = v.units
    assert len(units) >= 10
    rng = random.Random(7)
    for u in units.values():
        for _ in range(500):
            mag = rng.uniform(-1, 1) * 10.0 ** rng.randint(-12, 12)
            assert _root(Q_(mag, u)) == Q_(mag, u).to_root_units().magnitude, (mag, u)
    assert _root(2.5) == 2.5
    ns = compile_patch(list_patches()[0]).namespace(Settings())
    ns.values["T_wall"] = Q_(70.0, "degF")
    ns.roots = None
    assert _roots(ns) is None


def test_volts_written_as_text_are_volts_on_every_build() -> None:
    """A volts field may be text: a number ("5", "-(2.15)") or an expression that is
    dimensionless, read in volts.  Pint's path (a network's first build) reads it so;
    the fast path of every later build (every machine) read such a value in SI root
    units, 0.005 V for "5" (pint's root unit of mass is the gram).  The integrator's
    output from the closed form: e(t) = ic - gain * 5 V * t (it inverts), here
    -2.15 - 0.5 t, held inside the limiter's -(3) V."""
    import numpy as np

    from beac.engine.compile import Settings, compile_patch, parse_assignments
    from beac.engine.machine import Machine

    text = """
[patch]
title = "volts as text"
[parameters]
k = { value = "2", meaning = "a number" }
[elements.R1]
type = "reference"
volts = "5"
[elements.I1]
type = "integrator"
ic = "-(2.15)"
limit = { lo = "-(3)", hi = "k*10" }
inputs = [{ from = "R1", gain = 0.1 }]
[elements.S1]
type = "summer"
inputs = [{ from = "R1", gain = "k/k" }]
"""
    patch = loads_patch(text)
    net = compile_patch(patch)                       # its first build is pint's
    s = Settings()
    ns = net.namespace(s)
    pint_p = net._fill(s, ns, net._slow_numbers(ns))
    np.testing.assert_allclose(net.build_params(s), pint_p, rtol=1e-15, atol=0)
    s2 = parse_assignments({"k": 3}, net)
    fresh = compile_patch(loads_patch(text))
    np.testing.assert_allclose(net.build_params(s2), fresh._fill(
        s2, fresh.namespace(s2), fresh._slow_numbers(fresh.namespace(s2))), rtol=1e-15)
    m = Machine(patch)
    m.run_until(1.0)
    v = m.sim.signals()
    assert v[m.net.signal_index["R1"]] == 5.0
    assert v[m.net.signal_index["S1"]] == -5.0
    assert abs(v[m.net.signal_index["I1"]] - (-2.15 - 0.5)) < 1e-9
    m.run_until(3.0)                                  # the limiter holds it at -3 V
    assert abs(m.sim.signals()[m.net.signal_index["I1"]] + 3.0) < 1e-9


def test_names_an_expression_keeps_for_itself_are_refused() -> None:
    """A parameter, scale factor or derived quantity named like a constant (e, pi) or a
    function (max, sin) of the expressions would hide it in one reading and not in
    another: the patch is refused, naming the field."""
    base = '[patch]\ntitle = "t"\n[elements.R1]\ntype = "reference"\nvolts = 1\n'
    for section, name, kind in (("parameters", "e", "constant"), ("scale", "pi", "constant"),
                                ("derived", "max", "function"),
                                ("parameters", "sin", "function")):
        with pytest.raises(PatchError, match=f"is the name of a {kind} in expressions") as exc:
            loads_patch(base + f'[{section}]\n{name} = "2"\n')
        assert exc.value.field == f"{section}.{name}"


def test_a_setting_pint_refuses_is_refused_on_the_fast_path_too() -> None:
    """A network's later builds take the fast path; a value its walker would refuse (an
    exponent past 64, an intermediate result too large for a number) must be refused
    there as on a fresh network's first build, with the same error, never turned into
    a number (0.99**100, or 1/(k*k) = 0 for k = 1e200)."""
    from beac.engine.compile import Settings, parse_assignments

    text = """
[patch]
title = "t"
keep_parameters = ["n", "k"]
[parameters]
n = "2"
k = "3"
[elements.R1]
type = "reference"
volts = "%s"
"""
    for expr, bad in (("0.99**n", {"n": 100}), ("1/(k*k)", {"k": 1e200}),
                      ("sqrt(k - 2)", {"k": 1})):
        warm = compile_patch(loads_patch(text % expr))
        warm.build_params(Settings())
        errors = []
        for net in (warm, compile_patch(loads_patch(text % expr))):
            with pytest.raises(BeacError) as exc:
                net.build_params(parse_assignments(bad, net))
            errors.append((type(exc.value), str(exc.value)))
        assert errors[0] == errors[1], expr


def test_a_dimensionless_channel_scale_is_read_in_its_own_units() -> None:
    """A channel's scale that is dimensionless but written in units ("50 percent",
    "1 ft / 6 in") is that number, 0.5 and 2.0, on pint's path (a network's first
    channels, and every one of a patch with offset units) as on the fast path."""
    text = """
[patch]
title = "t"
keep_parameters = ["p", "a", "b"]
[parameters]
p = "50 percent"
a = "1 ft"
b = "6 in"
[elements.R1]
type = "reference"
volts = 1
[channels]
c = { signal = "R1", scale = "p", unit = "in" }
d = { signal = "R1", scale = "a/b", unit = "in" }
"""
    from beac.engine.compile import Settings

    offset = text.replace('"b"]', '"b", "T"]').replace('b = "6 in"', 'b = "6 in"\nT = "70 degF"')
    for t in (text, offset):                  # the second takes pint's path every time
        net = compile_patch(loads_patch(t))
        for _ in range(2):
            ch = net.channels(Settings())
            assert (ch["c"].factor, ch["d"].factor) == pytest.approx((0.5, 2.0), rel=1e-15)


def test_a_sweep_s_vectors_equal_a_fresh_network_s_for_every_patch() -> None:
    """A network that has filled a vector for settings changing some parameters and pots
    recomputes, for the next values of the same ones, only the slots they reach
    (``Network._fast_fill``).  Every vector must equal the one a fresh network fills in
    full, bit for bit, and a bad value must still get pint's error."""
    import numpy as np

    from beac.engine.compile import Settings, compile_patch, parse_assignments
    from beac.engine.patch import list_patches, load_patch
    from beac.engine.units import parse_quantity

    def full(patch, assignments):
        fresh = compile_patch(patch)
        fresh.build_params(Settings())                    # pint's; the next is the fast path
        return fresh.build_params(parse_assignments(assignments, fresh))

    checked = 0
    for patch in list_patches():
        net = compile_patch(patch)
        net.build_params(Settings())
        stated = {k: float(parse_quantity(s.value).magnitude)
                  for k, s in patch.parameters.items()}
        pots = list(patch.pots)[:1]
        for name, value in list(stated.items())[:4]:
            for factor in (1.01, 0.995, 1.02):
                a = {name: value * factor, **{p: 0.25 * factor for p in pots}}
                try:
                    want = full(patch, a)
                except BeacError as exc:      # a value out of this patch's range: same error
                    with pytest.raises(type(exc)):
                        net.build_params(parse_assignments(a, net))
                    continue
                got = net.build_params(parse_assignments(a, net))
                assert np.array_equal(got, want), (patch.id, name, factor)
                checked += 1
    assert checked > 100
    net = compile_patch(load_patch("pescara"))
    net.build_params(Settings())
    net.build_params(parse_assignments({"fuel_energy": 40000.0}, net))
    assert net._plans and all(len(p.slots) < 10 for p in net._plans.values())
    with pytest.raises(PatchError, match="P6"):
        net.build_params(parse_assignments({"fuel_energy": 1e9}, net))


def test_a_derived_quantity_follows_the_settings_it_reads_and_only_those() -> None:
    """pescara derives ``P_d = P_i*P_ratio`` and ``P_p = P_t``.  One that reads no setting
    is evaluated once per patch text and shared; one that reads a setting is evaluated
    with it, and the shared value is never the one a setting gave."""
    from beac.engine.patch import load_patch
    from beac.engine.scaling import namespace
    from beac.engine.units import Q_

    patch = load_patch("pescara")
    base = namespace(patch)
    p_i, ratio = base["P_i"], base["P_ratio"]
    assert base["P_d"].to("psi").magnitude == (p_i * ratio).to("psi").magnitude
    changed = namespace(patch, {"P_ratio": 3.5, "fuel_energy": 41000.0})
    assert changed["P_d"].to("psi").magnitude == (p_i * Q_(3.5, ratio.units)).to("psi").magnitude
    assert changed["P_p"] is base["P_p"]                 # reads no setting: shared
    again = namespace(patch, {"fuel_energy": 42000.0})
    assert again["P_d"] is base["P_d"]                   # not the value P_ratio=3.5 gave
    t = namespace(patch, {"P_t": "30 psi"})
    assert t["P_p"].to("psi").magnitude == 30.0 and namespace(patch)["P_p"] is base["P_p"]
