"""docs/adding-an-element.md, step by step: a toy element added through the public path.

The element is a first-order lag, ``de/dt = (u - e)/tau``, made of a summer and
an integrator (a composite): the test registers it, loads a patch that uses it,
runs it and checks it against the closed form ``e = u + (E0 - u) exp(-t/tau)``.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np
import pytest

from beac.analysis.runs import run_patch
from beac.engine.elements import (
    TYPES,
    DeclarationError,
    ElementType,
    Field,
    constant,
    register,
    unregister,
)
from beac.engine.errors import ExpressionError, PatchError
from beac.engine.patch import loads_patch


# -- step 1 of the document: the declaration (a module of its own) --------------------------
def _expand_lag(eid: str, f: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """``de/dt = (u - e)/tau``, ``e(0) = ic``: a summer inverts the input (``-u``) and an
    integrator with gain ``1/tau`` on it and on its own output gives
    ``de/dt = -(1/tau)(-u) - (1/tau) e``."""
    tau = constant(f["tau"])            # None: an expression, known when compiled
    if tau is not None and tau <= 0:
        raise PatchError("tau must be positive (a time constant, in seconds)", element=eid,
                         field="tau")
    gain = f"1/({f['tau']})"
    return {
        f"{eid}.neg": {"type": "summer", "inputs": [f["from"]]},
        eid: {"type": "integrator", "ic": f.get("ic", 0),
              "inputs": [{"from": f"{eid}.neg", "gain": gain}, {"from": eid, "gain": gain}]},
    }


LAG = ElementType(
    "lag",
    (Field("from", "signal", required=True), Field("tau", "number", required=True),
     Field("ic", "volts")),
    "first-order lag of its input: de/dt = (u - e)/tau, e(0) = ic (a summer and an "
    "integrator)",
    expand=_expand_lag)


@pytest.fixture
def lag() -> Iterator[ElementType]:
    register(LAG)
    yield LAG
    unregister("lag")


# -- step 2: a patch that uses it -------------------------------------------------------
PATCH = """
[patch]
title = "A first-order lag"

[parameters]
tau = { value = "0.5 s", meaning = "time constant of the lag" }

[elements.R1]
type = "reference"
volts = 10

[elements.L1]
type = "lag"
from = "R1"
tau = "tau"
ic = -5

[channels]
e = "L1"

[run]
until = 3
sample_dt = 0.01
"""


def test_the_lag_runs_and_matches_its_closed_form(lag: ElementType) -> None:
    patch = loads_patch(PATCH, source="lag.toml")
    assert set(patch.elements) == {"R1", "L1", "L1.neg"}
    assert patch.elements["L1"].type == "integrator"
    res = run_patch(patch)
    t = res.times
    exact = 10.0 + (-5.0 - 10.0) * np.exp(-t / 0.5)
    assert res.chunk.status == "ok"
    assert t[-1] == pytest.approx(3.0)
    assert np.max(np.abs(res.channel_volts("e") - exact)) < 1e-6


def test_the_lag_as_written_is_kept_beside_what_it_expands_to(lag: ElementType) -> None:
    patch = loads_patch(PATCH.replace('from = "R1"', 'from = "R1"\nmeaning = "the lag"'))
    assert patch.composites["L1"].fields["meaning"] == "the lag"
    assert patch.elements["L1"].fields["inputs"][0].source == "L1.neg"


# -- step 3: the errors a user of the element gets -----------------------------------
@pytest.mark.parametrize(("text", "element", "field", "words"), [
    (PATCH.replace('tau = "tau"\n', ""), "L1", "tau", "a lag needs 'tau'"),
    (PATCH.replace('ic = -5', 'ic = -5\ngain = 2'), "L1", "gain", "unknown key 'gain'"),
    (PATCH.replace('from = "R1"', 'from = "R9"'), "L1", "from", "unknown signal 'R9'"),
    (PATCH.replace('tau = "tau"', "tau = true"), "L1", "tau", "expected a number"),
    # refused by the lag's own expand: the loader adds the file, as to every other error
    (PATCH.replace('tau = "tau"', "tau = -0.5"), "L1", "tau", "tau must be positive"),
    (PATCH.replace('tau = "tau"', 'tau = "-0.5"'), "L1", "tau", "tau must be positive"),
    # a composite's hardware errors are its parts': the message says which part has which
    (PATCH + "\n[errors.L1]\noffset = 1.0\n", "L1", "errors.L1.offset",
     "an integrator has no hardware error 'offset' (it has: drift); 'L1' is part of the lag "
     "L1, whose parts have their own hardware errors: L1.neg (summer: offset), L1 "
     "(integrator: drift)"),
    # found when the patch is compiled, in a gain the lag's expand built from its tau:
    # reported on the lag, with its part, and with the parameter the typo meant
    (PATCH.replace('tau = "tau"', 'tau = "taux"'), "L1", "inputs[0].gain",
     "unknown name 'taux' (known names: RC, V) in '1/(taux)'; did you mean 'tau', a "
     "parameter the patch declares and nothing else reads? (in 'L1', part of the lag L1)"),
    # a unit written in the lag's field, found inside the gain built from it
    (PATCH.replace('tau = "tau"', 'tau = "0.5 s"'), "L1", "inputs[0].gain",
     "cannot parse expression '1/(0.5 s)': invalid syntax (a number with a unit is a "
     "parameter: write it in [parameters], e.g. tau = \"0.5 s\", and use its name here) "
     "(in 'L1', part of the lag L1)"),
])
def test_a_lag_with_bad_fields_says_what_to_fix(lag: ElementType, text: str, element: str,
                                                field: str, words: str) -> None:
    with pytest.raises(PatchError) as exc:
        run_patch(loads_patch(text, source="lag.toml"))
    assert exc.value.source == "lag.toml"
    assert exc.value.element == element
    assert exc.value.field == field
    assert words in exc.value.message


def test_without_registering_it_the_type_is_unknown() -> None:
    with pytest.raises(PatchError, match="unknown element type 'lag'"):
        loads_patch(PATCH)


# -- the registry refuses declarations it could not run -----------------------------------
def _lower_nothing(b: Any, el: Any) -> None:  # pragma: no cover - never lowered
    pass


@pytest.mark.parametrize(("etype", "words"), [
    (ElementType("summer", (), "again", lower=_lower_nothing), "already registered"),
    (ElementType("Lag", (), "x", expand=_expand_lag), "lower case"),
    (ElementType("toy", (), "", expand=_expand_lag), "needs a description"),
    (ElementType("toy", (), "x"), "exactly one of 'lower'"),
    (ElementType("toy", (), "x", lower=_lower_nothing, expand=_expand_lag),
     "exactly one of 'lower'"),
    (ElementType("toy", (Field("u", "wire"),), "x", expand=_expand_lag), "unknown kind 'wire'"),
    (ElementType("toy", (Field("u", "signal"), Field("u", "volts")), "x", expand=_expand_lag),
     "declared twice"),
    (ElementType("toy", (Field("type", "signal"),), "x", expand=_expand_lag), "not 'type'"),
    (ElementType("toy", (Field("r", "element"),), "x", expand=_expand_lag), "needs 'of'"),
    (ElementType("toy", (Field("k", "choice"),), "x", expand=_expand_lag), "needs 'choices'"),
    (ElementType("toy", (Field("ins", "inputs"),), "x", expand=_expand_lag),
     "must be named 'inputs'"),
    (ElementType("toy", (), "x", amplifier=True, expand=_expand_lag),
     "takes its amplifiers, errors and checks"),
])
def test_the_registry_refuses_bad_declarations(etype: ElementType, words: str) -> None:
    with pytest.raises(DeclarationError, match=words):
        register(etype)
    assert TYPES["summer"].lower is not _lower_nothing
    assert "toy" not in TYPES and "Lag" not in TYPES


def test_a_composite_must_name_its_output_after_itself(lag: ElementType) -> None:
    def bad(eid: str, f: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
        return {"X": {"type": "reference", "volts": 1}}

    register(ElementType("toy", (), "a reference under another name", expand=bad))
    try:
        with pytest.raises(PatchError, match="no element named 'T1'"):
            loads_patch('[patch]\ntitle = "t"\n[elements.T1]\ntype = "toy"\n')
    finally:
        unregister("toy")


@pytest.mark.parametrize(("value", "expected"), [
    (2, 2.0), (-0.5, -0.5), ("-3", -3.0), (" 2.5e3 ", 2500.0), (".5", 0.5),
    ("tau", None), ("2*3", None), ("-(3)", None), ("nan", None), ("1_000", None),
    (True, None), (None, None),
])
def test_constant_reads_a_field_that_is_a_number_and_nothing_else(value: Any,
                                                                  expected: float | None) -> None:
    assert constant(value) == expected


def test_an_error_from_expand_keeps_its_kind_and_gains_the_file() -> None:
    def bad(eid: str, f: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
        raise ExpressionError("the toy cannot read its level", element=eid, field="level")

    register(ElementType("toy", (Field("level", "volts"),), "a toy that refuses itself",
                         expand=bad))
    try:
        with pytest.raises(ExpressionError) as exc:
            loads_patch('[patch]\ntitle = "t"\n[elements.T1]\ntype = "toy"\nlevel = 1\n',
                        source="toy.toml")
    finally:
        unregister("toy")
    assert str(exc.value) == "toy.toml, element T1, field 'level': the toy cannot read its level"
    assert exc.value.args == (str(exc.value),)
