"""Item 7: bad input gets a 4xx with a JSON body naming what to fix, never a 5xx or a
dropped connection: overflowing numbers, deeply nested TOML, lone surrogates."""

from __future__ import annotations

import json

import httpx
import pytest
from secutil import Server, fig06_text, healthz_watch

pytestmark = pytest.mark.timeout(60)

BIG = "1" + "0" * 400
FIG06 = '"patch": "fig06_mass_spring"'


def _ic_patch() -> str:
    text = fig06_text()
    assert "ic = 0\n" in text
    return text.replace("ic = 0\n", f"ic = {BIG}\n", 1)


CASES: dict[str, tuple[str, bytes]] = {
    # OverflowError: pint integers, a huge exponent, a 400-digit literal, a huge TOML IC
    "pint integer": ("/api/sessions", b'{%s, "settings": {"m": "10**400 slug"}}' % FIG06.encode()),
    "slug**1e300": ("/api/sessions", b'{%s, "settings": {"m": "slug**1e300"}}' % FIG06.encode()),
    "400-digit JSON literal": ("/api/sessions",
                               b'{%s, "settings": {"P1": %s}}' % (FIG06.encode(), BIG.encode())),
    "400-digit string": ("/api/runs", b'{%s, "settings": {"m": "%s slug"}}'
                         % (FIG06.encode(), BIG.encode())),
    "huge TOML integer IC": ("/api/runs", json.dumps({"patch_text": _ic_patch(),
                                                      "until": 1}).encode()),
    # RecursionError
    "TOML nested 2000 deep": ("/api/runs", json.dumps(
        {"patch_text": "x = " + "[" * 2000 + "]" * 2000 + "\n", "until": 1}).encode()),
    "TOML tables nested 2000 deep": ("/api/runs", json.dumps(
        {"patch_text": "x = " + "{a = " * 2000 + "1" + "}" * 2000 + "\n", "until": 1}).encode()),
    # UnicodeEncodeError: a lone surrogate echoed in an error message
    "surrogate in outputs": ("/api/runs", b'{%s, "outputs": ["\\ud800"]}' % FIG06.encode()),
    "surrogate as a patch id": ("/api/sessions", b'{"patch": "\\ud800"}'),
    "surrogate as a run patch id": ("/api/runs", b'{"patch": "\\ud800"}'),
    "surrogate as a setting name": ("/api/sessions",
                                    b'{%s, "settings": {"\\ud800": 1}}' % FIG06.encode()),
    "surrogate as a setting value": ("/api/runs",
                                     b'{%s, "settings": {"m": "\\ud800"}}' % FIG06.encode()),
    "surrogate as a grid axis": ("/api/sweeps", b'{%s, "until": 1, "grid": {"\\ud800": '
                                 b'{"start": 1, "stop": 2, "count": 2}}}' % FIG06.encode()),
    "surrogate as a grid unit": ("/api/sweeps", b'{%s, "until": 1, "grid": {"m": '
                                 b'{"start": 1, "stop": 2, "count": 2, "unit": "\\ud800"}}}'
                                 % FIG06.encode()),
    "surrogate in an inline patch": ("/api/runs", b'{"patch_text": "[patch]\\ntitle = 1\\n'
                                     b'[elements.\\ud800]\\ntype = \\"summer\\"\\n"}'),
    "surrogate in a render name": ("/api/render/svg", b'{"kind": "xy", "x": {"name": '
                                   b'"\\ud800", "per_volt": 0, "volts": [1]}, "y": {"name": '
                                   b'"y", "volts": [1]}}'),
    # NaN and Infinity (Python's JSON reader takes them) where validation refuses them:
    # echoed back, they must not break the error's own JSON
    "NaN as a sweep's rtol": ("/api/sweeps", b'{%s, "until": 1, "rtol": NaN, "grid": {"m": '
                              b'{"start": 1, "stop": 2, "count": 2}}}' % FIG06.encode()),
    "Infinity as a grid count": ("/api/sweeps", b'{%s, "until": 1, "grid": {"m": {"start": '
                                 b'1, "stop": 2, "count": Infinity}}}' % FIG06.encode()),
    "NaN as a patch id": ("/api/sessions", b'{"patch": NaN}'),
    "NaN in a run's outputs": ("/api/runs", b'{%s, "outputs": [NaN]}' % FIG06.encode()),
    "-Infinity in an unknown field": ("/api/runs", b'{%s, "zzz": -Infinity}' % FIG06.encode()),
    # a 503 for bad client data: a scale the plot cannot draw
    "denormal per_volt": ("/api/render/svg", b'{"kind": "xy", "x": {"name": "x", "per_volt": '
                          b'1e-320, "volts": [1, 2]}, "y": {"name": "y", "volts": [1, 2]}}'),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_gets_a_4xx_with_a_json_body(server: Server, case: str) -> None:
    path, body = CASES[case]
    with healthz_watch(server):
        try:
            r = httpx.post(f"{server.http}{path}", content=body, timeout=15,
                           headers={"Content-Type": "application/json"})
        except httpx.TransportError as exc:
            pytest.fail(f"{case}: the connection was dropped ({type(exc).__name__})")
        assert 400 <= r.status_code < 500, f"{case}: {r.status_code} {r.text[:300]}"
        assert "detail" in r.json(), r.text[:300]
