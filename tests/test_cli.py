"""The command line: every patch runs and prints its JSON."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from beac.cli import main
from beac.engine.patch import list_patches

PATCHES = [p.id for p in list_patches()]


def test_patches_lists_every_runnable_patch(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["patches", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert {p["id"] for p in listed} == set(PATCHES)
    assert all(p["kind"] == "patch" and p["title"] for p in listed)
    assert {"fig06_mass_spring", "fig09_isentropic", "fig25_relay_driver"} <= set(PATCHES)


@pytest.mark.parametrize("patch", PATCHES)
def test_run_json_for_every_patch(patch: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", patch, "--until", "3", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["patch"] == patch and data["status"] == "ok"
    assert data["until_computer_s"] == 3.0
    assert set(data) >= {"settings", "final", "overloads", "metrics"}
    assert data["metrics"]  # every patch declares metrics


def test_until_real_scales_by_alpha_t(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "fig06_mass_spring", "--until-real", "2", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["until_computer_s"] == pytest.approx(2.0 * data["alpha_t"])


def test_set_pot_parameter_and_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "fig09_isentropic", "--until", "2", "--json", "--set", "P_p=45 psi",
                 "--set", "A2.errors=on", "--set", "A2.gain_np=0.02"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["settings"]["parameters"]["P_p"] == "45 psi"
    assert data["settings"]["hardware_errors"]["A2"]["gain_np"] == 0.02
    assert data["final"]["channels"]["P_E"]["value"] == pytest.approx(45.0)


@pytest.mark.parametrize("argv, words", [
    (["run", "nope"], "no patch 'nope'"),
    (["run", "fig06_mass_spring", "--set", "P1=2"], "field 'P1': pot setting 2.0 is outside"),
    (["run", "fig06_mass_spring", "--set", "P1"], "--set takes NAME=VALUE"),
    (["run", "fig06_mass_spring", "--until", "-5"], "field 'until'"),
])
def test_errors_print_one_line_and_exit_2(argv: list[str], words: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1


def test_console_script_is_installed() -> None:
    out = subprocess.run([sys.executable, "-m", "beac.cli", "run", "fig06_mass_spring",
                          "--until", "1", "--json"], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout)["status"] == "ok"


def test_set_initial_conditions_take_effect_from_the_start(
        capsys: pytest.CaptureFixture[str]) -> None:
    """A parameter that sets an initial condition (P_b0: the bounce integrator's IC) applies
    at t = 0, not from the first chunk boundary."""
    assert main(["run", "pescara", "--set", "P_b0=250 psi", "--until", "1e-6",
                 "--sample-dt", "1e-6", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["final"]["channels"]["P_b"]["value"] == pytest.approx(250.0, rel=1e-6)
