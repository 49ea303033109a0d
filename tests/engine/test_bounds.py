"""Nothing a user types may hang or balloon the process; every bad value names its field.

Each hostile value below once reached pint's parser (``9**9**9 slug`` held the
process for minutes), Python's float conversion (OverflowError), tomllib's
recursion (RecursionError) or a quadratic compile step.  Each must now be a
BeacError subclass naming the field, and come back at once: the timeout marks
are guards that turn a regression into a failure instead of a hang, not speed
assertions.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from beac.engine import patch as patch_mod
from beac.engine.compile import MAX_CONE, compile_patch, parse_assignments
from beac.engine.errors import (
    BeacError,
    ExpressionError,
    PatchError,
    SettingError,
    UnitError,
    listing,
    shown,
)
from beac.engine.expressions import evaluate
from beac.engine.patch import (
    INCLUDE_HINT,
    MAX_ELEMENTS,
    MAX_INCLUDES,
    MAX_INPUTS,
    MAX_INPUTS_PER_ELEMENT,
    MAX_NESTING,
    load_patch,
    load_runnable,
    loads_patch,
)
from beac.engine.units import parse_quantity, parse_unit

HUGE = 10 ** 400
HEAD = '[patch]\ntitle = "t"\n'


def _settings_error(assignments: dict[str, object]) -> SettingError:
    net = compile_patch(load_runnable("fig06_mass_spring"))
    with pytest.raises(SettingError) as exc:
        net.build_params(parse_assignments(assignments, net))
    return exc.value


# -- quantities: the project's reader, not pint's parser ---------------------------------

BOMBS = [
    ("9**9**9 slug", "exponent larger than 64"),
    ("10**10**7", "exponent larger than 64"),
    ("slug**1e300", "exponent larger than 64"),
    ("2**1024", "exponent larger than 64"),
    ("(2**60)**16 * (2**60)**16 slug", "too large"),
    ("1" * 100 + " slug", "a number longer than 40 characters"),
    ("1" * 400, "longer than 200 characters"),
    ("1e400 slug", "too large"),
    ("nan slug", "not a finite number"),
    ("2 slug; import os", "unexpected character ';'"),
    ("x" * 50 + " slug", "a unit name longer than 40"),
]


@pytest.mark.timeout(10)
@pytest.mark.parametrize("text, words", BOMBS)
def test_a_hostile_quantity_is_refused_at_once(text: str, words: str) -> None:
    with pytest.raises(UnitError) as exc:
        parse_quantity(text, field="m")
    assert exc.value.field == "m"
    assert words in exc.value.message
    assert len(exc.value.message) < 300


@pytest.mark.timeout(10)
@pytest.mark.parametrize("text, words", BOMBS)
def test_a_hostile_parameter_setting_is_a_setting_error_naming_it(text: str, words: str) -> None:
    err = _settings_error({"m": text})
    assert err.field == "m" and words in err.message


@pytest.mark.timeout(10)
def test_an_unknown_unit_is_named_with_a_suggestion() -> None:
    with pytest.raises(UnitError) as exc:
        parse_quantity("1 slgu", field="m")
    assert exc.value.message == "unknown unit 'slgu' in '1 slgu': did you mean 'slug'?"
    err = _settings_error({"m": "2 slgu"})
    assert err.field == "m" and "did you mean 'slug'" in err.message


@pytest.mark.timeout(10)
@pytest.mark.parametrize("text, words", [
    ("9**9**9", "exponent larger than 64"),
    ("ft**99", "exponent larger than 64"),
    ("30 psi", "a unit has no number"),
    ("ft/0", "division by zero"),
    ("psii", "did you mean 'psi'"),
    ("-" * 150 + "ft", "more than 80"),
])
def test_a_hostile_unit_string_is_refused(text: str, words: str) -> None:
    with pytest.raises(UnitError) as exc:
        parse_unit(text, field="grid.m.unit")
    assert exc.value.field == "grid.m.unit" and words in exc.value.message


def test_a_power_of_a_unit_is_whole_or_a_simple_fraction() -> None:
    # pint would keep a cache entry for every distinct power: ft**1.0000001, ft**1.0000002, ...
    with pytest.raises(UnitError) as exc:
        parse_quantity("1 ft**1.0000001", field="m")
    assert exc.value.field == "m" and "simple fraction" in exc.value.message
    assert parse_quantity("1 ft**0.33333333331") == parse_quantity("1 ft**(1/3)")
    assert parse_quantity("2 ft**1.5").units == parse_unit("ft**(3/2)")
    # a dimensionless base takes any power (a polytropic exponent k = 1.37)
    assert evaluate("x**1.37", {"x": 2.0}).magnitude == 2.0 ** 1.37


@pytest.mark.timeout(10)
def test_a_channel_unit_of_an_inline_patch_is_read_by_the_engine() -> None:
    text = HEAD + ('[elements.A1]\ntype = "reference"\nvolts = 1\n'
                   '[channels.x]\nsignal = "A1"\nscale = "1 ft/V"\nunit = "ft**9**9**9"\n')
    with pytest.raises(UnitError) as exc:
        loads_patch(text)
    assert exc.value.field == "channels.x.unit"


# -- numbers Python cannot turn into floats ---------------------------------------------------

def test_a_huge_json_number_as_a_parameter_pot_or_error_names_the_field() -> None:
    err = _settings_error({"m": HUGE})
    assert err.field == "m" and "(401 digits)" in err.message and "0" * 50 not in err.message
    err = _settings_error({"P1": HUGE})
    assert err.field == "P1" and "(401 digits)" in err.message
    err = _settings_error({"A1.drift": HUGE})
    assert err.field == "A1.drift" and "too large" in err.message
    err = _settings_error({"P1": float("inf")})
    assert err.field == "P1"


def test_a_pot_set_to_a_long_text_is_refused_with_the_text_cut() -> None:
    err = _settings_error({"P1": "9" * 300})
    assert err.field == "P1" and "(300 characters)" in err.message and len(err.message) < 200


@pytest.mark.parametrize("body, field", [
    (f'[elements.A1]\ntype = "integrator"\ninputs = ["A1"]\nic = {HUGE}\n', "ic"),
    (f'[pots]\nP1 = {{ setting = {HUGE} }}\n[elements.A1]\ntype = "reference"\nvolts = 1\n',
     "pots.P1"),
    (f'[elements.A1]\ntype = "reference"\nvolts = 1\n[run]\nuntil = {HUGE}\n', "run.until"),
    (f'[elements.A1]\ntype = "integrator"\ninputs = ["A1"]\n[errors.A1]\ndrift = {HUGE}\n',
     "errors.A1.drift"),
    (f'[elements.A1]\ntype = "reference"\nvolts = 1\n[elements.F1]\ntype = "funcgen"\n'
     f'from = "A1"\npoints = [[0, 0], [{HUGE}, 1]]\n', "points[1]"),
    (f'[parameters]\nm = {HUGE}\n[elements.A1]\ntype = "reference"\nvolts = 1\n',
     "parameters.m"),
])
def test_a_huge_toml_integer_is_a_patch_error_naming_the_field(body: str, field: str) -> None:
    with pytest.raises(PatchError) as exc:
        loads_patch(HEAD + body)
    assert exc.value.field == field
    assert "0" * 50 not in str(exc.value)


@pytest.mark.parametrize("text", ["2**1024", "1e308*10", "1" * 400, "exp(1000)"])
def test_an_expression_too_large_for_a_float_is_an_expression_error(text: str) -> None:
    with pytest.raises(ExpressionError) as exc:
        evaluate(text, {}, field="pots.P1")
    assert exc.value.field == "pots.P1"
    assert "1" * 100 not in exc.value.message


# -- TOML that would make tomllib recurse ----------------------------------------------------

@pytest.mark.parametrize("text", [
    HEAD + "x = " + "[" * 2000 + "]" * 2000 + "\n",
    HEAD + "x = " + "{a = " * 2000 + "1" + "}" * 2000 + "\n",
    HEAD + "[plot]\n" + ".".join(["a"] * 2000) + " = 1\n",
])
def test_toml_nested_thousands_deep_is_a_patch_error(text: str) -> None:
    with pytest.raises(PatchError) as exc:
        loads_patch(text, source="deep.toml")
    assert f"more than {MAX_NESTING} levels deep" in exc.value.message
    assert exc.value.source == "deep.toml"


def test_brackets_inside_strings_and_comments_are_not_nesting() -> None:
    text = (HEAD.replace('"t"', '"[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[["')
            + "# " + "[" * 100 + "\n" + '[elements.A1]\ntype = "reference"\nvolts = 1\n')
    assert list(loads_patch(text).elements) == ["A1"]


# -- patch size ------------------------------------------------------------------------------

def _chain(n: int) -> str:
    """``n`` summers, each reading the one before; written last first."""
    blocks = [f'[elements.S{i}]\ntype = "summer"\ninputs = ["{f"S{i - 1}" if i > 1 else "R"}"]\n'
              for i in range(n, 0, -1)]
    return HEAD + '[elements.R]\ntype = "reference"\nvolts = 1\n' + "".join(blocks)


@pytest.mark.timeout(120)
def test_eight_thousand_chained_summers_load_and_compile_to_a_linear_sequence() -> None:
    net = compile_patch(loads_patch(_chain(8000)))
    assert net.ops.shape[0] == 8001
    # the last summer reads the first through 8,000 inversions of +1 V
    assert net.op_index["S8000"] == 8000
    # every guard reads either its own cone (at most MAX_CONE entries) or the whole network
    full = net.ops.shape[0] + net.n_states
    lengths = net.guards[:, 5] - net.guards[:, 4]
    assert all(n <= MAX_CONE or (c0 == 0 and n == full)
               for n, c0 in zip(lengths, net.guards[:, 4], strict=True))
    # quadratic was 4 guards x 8,000 x 4,000 entries; linear is the network plus short cones
    assert len(net.seq) < full + MAX_CONE * MAX_CONE


def test_more_elements_than_allowed_is_refused_with_limit_and_count() -> None:
    n = MAX_ELEMENTS + 1
    text = HEAD + "".join(f'[elements.R{i}]\ntype = "reference"\nvolts = 1\n' for i in range(n))
    with pytest.raises(PatchError) as exc:
        loads_patch(text)
    assert exc.value.field == "elements"
    assert str(n) in exc.value.message and str(MAX_ELEMENTS) in exc.value.message


def test_more_inputs_on_one_element_than_allowed_is_refused() -> None:
    n = MAX_INPUTS_PER_ELEMENT + 1
    wires = ", ".join(['"R"'] * n)
    text = HEAD + ('[elements.R]\ntype = "reference"\nvolts = 1\n[elements.S]\ntype = "summer"\n'
                   f"inputs = [{wires}]\n")
    with pytest.raises(PatchError) as exc:
        loads_patch(text)
    assert exc.value.field == "inputs" and exc.value.element == "S"
    assert f"{n} inputs" in exc.value.message and str(MAX_INPUTS_PER_ELEMENT) in exc.value.message


def test_more_wires_in_all_than_allowed_is_refused() -> None:
    per = MAX_INPUTS_PER_ELEMENT
    n = MAX_INPUTS // per + 1
    wires = ", ".join(['"R"'] * per)
    text = HEAD + '[elements.R]\ntype = "reference"\nvolts = 1\n' + "".join(
        f'[elements.S{i}]\ntype = "summer"\ninputs = [{wires}]\n' for i in range(n))
    with pytest.raises(PatchError) as exc:
        loads_patch(text)
    assert exc.value.field == "elements"
    assert f"{n * per} inputs" in exc.value.message and str(MAX_INPUTS) in exc.value.message


@pytest.mark.timeout(30)
def test_four_hundred_includes_of_pescara_are_refused_at_the_limit() -> None:
    text = HEAD + "".join(f'[include.p{i}]\npatch = "pescara"\nprefix = "p{i}"\n'
                          for i in range(400))
    with pytest.raises(PatchError) as exc:
        loads_patch(text)
    assert f"more than {MAX_INCLUDES} includes" in exc.value.message
    # each include of pescara counts itself and pescara's own (nested) includes
    per = 1 + len(load_runnable("pescara").includes)
    assert exc.value.field == f"include.p{MAX_INCLUDES // per}" and exc.value.source == "<patch>"


def test_included_elements_are_counted_against_their_limit(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # fig06_mass_spring has 3 elements and no includes of its own
    monkeypatch.setattr(patch_mod, "MAX_INCLUDED_ELEMENTS", 5)
    text = HEAD + "".join(f'[include.p{i}]\npatch = "fig06_mass_spring"\nprefix = "p{i}"\n'
                          for i in range(2))
    with pytest.raises(PatchError) as exc:
        loads_patch(text)
    assert exc.value.field == "include.p1"
    assert "6 elements" in exc.value.message and "the 5 allowed" in exc.value.message


# -- includes come from the library only -----------------------------------------------------

@pytest.mark.parametrize("ref", ["/etc/passwd", "../../etc/passwd", "patches/pescara.toml",
                                 "pescara.toml", "parts/../pescara", "~/x", ""])
def test_an_include_that_is_not_a_library_id_is_refused(ref: str) -> None:
    text = HEAD + f'[include.x]\npatch = "{ref}"\n'
    with pytest.raises(PatchError) as exc:
        loads_patch(text)
    assert exc.value.field == "include.x.patch"
    assert INCLUDE_HINT in exc.value.message


def test_an_include_by_path_never_reads_the_file(tmp_path: Path) -> None:
    secret = tmp_path / "secret.toml"
    secret.write_text('[patch]\ntitle = "t"\nsecret_key_xyz = [\n', encoding="utf-8")
    with pytest.raises(PatchError) as exc:
        loads_patch(HEAD + f'[include.x]\npatch = "{secret}"\n')
    assert "secret_key_xyz" not in str(exc.value) and "TOML" not in str(exc.value)
    assert INCLUDE_HINT in exc.value.message


def test_a_users_own_file_loads_but_its_includes_resolve_in_the_library(tmp_path: Path) -> None:
    (tmp_path / "beside.toml").write_text(HEAD + '[elements.A1]\ntype = "reference"\n'
                                          'volts = 1\n', encoding="utf-8")
    own = tmp_path / "own.toml"
    own.write_text(HEAD + '[include.stroke]\npatch = "fig11_artificial_stroke"\n',
                   encoding="utf-8")
    assert load_patch(str(own)).includes == ["fig11_artificial_stroke"]
    own.write_text(HEAD + '[include.b]\npatch = "beside"\n', encoding="utf-8")
    with pytest.raises(PatchError) as exc:
        load_patch(str(own))
    assert exc.value.field == "include.b.patch" and "no patch 'beside'" in exc.value.message


def test_a_misspelt_include_gets_a_suggestion() -> None:
    with pytest.raises(PatchError) as exc:
        loads_patch(HEAD + '[include.x]\npatch = "parts/enigne"\n')
    assert "did you mean 'parts/engine'" in exc.value.message


# -- load_runnable ---------------------------------------------------------------------------

def test_load_runnable_loads_a_patch_of_the_library() -> None:
    p = load_runnable("pescara")
    assert p.id == "pescara" and p.kind == "patch"


def test_load_runnable_suggests_for_an_unknown_id() -> None:
    with pytest.raises(PatchError) as exc:
        load_runnable("pescarra")
    assert exc.value.field == "patch"
    assert exc.value.message.startswith("no patch 'pescarra': did you mean 'pescara'")
    assert exc.value.message.endswith("(see /api/patches or 'beac patches')")


def test_load_runnable_refuses_a_part() -> None:
    with pytest.raises(PatchError) as exc:
        load_runnable("parts/engine")
    assert exc.value.field == "patch"
    assert "is a sub-circuit, not a runnable patch" in exc.value.message


@pytest.mark.parametrize("ref", ["/etc/passwd", "../pescara", "pescara.toml", "a" * 81, "",
                                 "\ud800", "parts/../pescara", 3])
def test_load_runnable_takes_an_id_never_a_path(ref: object) -> None:
    with pytest.raises(PatchError) as exc:
        load_runnable(ref)  # type: ignore[arg-type]
    assert exc.value.field == "patch"
    assert len(exc.value.message) < 200
    str(exc.value).encode("utf-8")      # a lone surrogate is shown escaped


# -- messages --------------------------------------------------------------------------------

def test_a_long_number_in_a_message_is_its_first_digits_and_its_length() -> None:
    assert shown(10 ** 300) == "100000... (301 digits)"
    assert shown(-(10 ** 20)) == "-100000... (21 digits)"
    assert shown(123) == "123"
    assert shown("x" * 500).endswith("...' (500 characters)") and len(shown("x" * 500)) < 100
    assert shown("\ud800") == "'\\ud800'"


def test_a_list_cut_short_says_how_many_more() -> None:
    assert listing(["a", "b", "c"], 2) == "a, b, ... and 1 more"
    assert listing([]) == "none"
    net = compile_patch(load_runnable("pescara"))
    with pytest.raises(SettingError) as exc:
        parse_assignments({"nope": 1}, net)
    assert f"and {len(net.patch.pots) - 8} more" in exc.value.message


def test_every_refusal_here_is_a_beac_error() -> None:
    # the API maps BeacError to a 4xx; anything else would be a 500
    for fn in (lambda: parse_quantity("9**9**9 slug"), lambda: loads_patch("x = " + "[" * 999),
               lambda: load_runnable("nope")):
        with pytest.raises(BeacError):
            fn()


@pytest.mark.timeout(60)
def test_any_jumble_of_quantity_tokens_is_a_value_or_a_beac_error() -> None:
    """Random texts from the quantity alphabet: never another exception (a 500 in the API)."""
    import random

    atoms = ["ft", "lbf", "s", "2", "0", "1e308", "9", "-", "+", "*", "/", "**", "^", "(", ")",
             " ", "degF", "degC", "psi", "1.5", "per", "square", "²", "⁻", "·", "°", "%",
             "dimensionless", "inf", "kdegC", "e", "pi", ".", ",", "\ud800", "x"]
    rng = random.Random(12)
    outcomes = {"value": 0, "refused": 0}
    for _ in range(3000):
        text = "".join(rng.choice(atoms) for _ in range(rng.randint(1, 12)))
        for read in (parse_quantity, parse_unit, lambda t: evaluate(t, {"ft": 1.0})):
            try:
                read(text)
                outcomes["value"] += 1
            except BeacError:
                outcomes["refused"] += 1
    assert outcomes["value"] > 100 and outcomes["refused"] > 100
