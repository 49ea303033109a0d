"""A schemathesis run (``--checks all``) against the shared server's own OpenAPI, with
real patch, session and job ids supplied so that generated requests get past
validation.  The run happens once; one test asserts it found no server error (the
issue's criterion), the other that the checks kept below found nothing either."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import httpx
import pytest
from secutil import Server, create_session

MAX_EXAMPLES = 6
"""Per operation and phase: the whole run takes one to two minutes here."""
MAX_RESPONSE_S = 60
"""ST112's limit: a report is built in a render worker (the digital reference, every
figure) and may take tens of seconds the first time on a loaded machine; the server's
own limit for it is BEAC_RENDER_TIMEOUT_S."""
RUN_TIMEOUT_S = 240

RELAXED = {
    # ST202 (positive_data_acceptance): the schema cannot say which setting names a
    # patch has, which names a sweep swept or which figure names a run draws, so
    # schema-valid requests with made-up names are rightly refused with a 422 naming
    # the field.
    "ST202",
    # ST204/ST205 (unsupported_method, allow_header_conformance): Starlette's
    # StaticFiles, mounted at "/" for the console, answers methods no route has with 405
    # and its own "Allow: GET, HEAD"; no API route is involved.
    "ST204", "ST205",
    # ST301 (use_after_free): DELETE on a run or sweep cancels it; the job and what it
    # computed stay readable by design (documented on the routes).
    "ST301",
}


def _bindings(spec: dict[str, Any], ids: dict[str, list[str]]) -> dict[str, Any]:
    """Which dictionary feeds which parameter, by the parameter's name (the names may
    change with the routes; the meaning does not)."""
    params: dict[str, Any] = {"body.patch": {"dictionary": "patches", "probability": 0.9}}
    for ops in spec["paths"].values():
        for op in ops.values():
            for p in op.get("parameters", []):
                name = p["name"]
                low = name.lower()
                if low == "wait":
                    params[name] = 0.5        # long polls: bounded, not up to 60 s
                elif "patch" in low:
                    params[name] = {"dictionary": "patches", "probability": 0.9}
                elif low in ("sid", "session_id", "session", "id_or_viewer") or \
                        low.startswith("session"):
                    params[name] = {"dictionary": "sessions", "probability": 0.9}
                elif low in ("jid", "job_id", "run_id", "sweep_id", "job"):
                    params[name] = {"dictionary": "jobs", "probability": 0.9}
                elif "token" in low:
                    params[name] = {"dictionary": "tokens", "probability": 0.9}
    assert all(ids.values()), ids
    return params


def _toml(ids: dict[str, list[str]], params: dict[str, Any]) -> str:
    lines = []
    for name, values in ids.items():
        lines += [f"[dictionaries.{name}]", f"values = {json.dumps(values)}", ""]
    lines.append("[parameters]")
    for key, val in params.items():
        if isinstance(val, dict):
            lines.append(f'{json.dumps(key)} = {{ dictionary = "{val["dictionary"]}", '
                         f'probability = {val["probability"]} }}')
        else:
            lines.append(f"{json.dumps(key)} = {json.dumps(val)}")
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def report(shared: Any, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    srv: Server = shared.server
    s = create_session(srv)
    run = httpx.post(f"{srv.http}/api/runs", timeout=15,
                     json={"patch": "fig06_mass_spring", "until": 2}).json()["id"]
    sweep = httpx.post(f"{srv.http}/api/sweeps", timeout=15, json={
        "patch": "fig06_mass_spring", "until": 1,
        "grid": {"v": {"start": 0.1, "stop": 0.4, "count": 2}}}).json()["id"]
    for kind, jid in (("runs", run), ("sweeps", sweep)):
        httpx.get(f"{srv.http}/api/{kind}/{jid}?wait=30", timeout=40)
    ids = {"patches": ["fig06_mass_spring", "fig23_friction", "pescara"],
           "sessions": [s["id"]] + ([s["viewer"]] if s.get("viewer") else []),
           "jobs": [run, sweep], "tokens": [s["token"]]}
    spec = httpx.get(f"{srv.http}/openapi.json", timeout=15).json()
    d = tmp_path_factory.mktemp("schemathesis")
    cfg = d / "schemathesis.toml"
    cfg.write_text(_toml(ids, _bindings(spec, ids)), encoding="utf-8")
    out = d / "report.json"
    cmd = [sys.executable, "-c", "from schemathesis.cli import schemathesis; schemathesis()",
           "--config-file", str(cfg), "run", f"{srv.http}/openapi.json",
           "--checks", "all", "--max-examples", str(MAX_EXAMPLES), "--workers", "1",
           "--request-timeout", str(MAX_RESPONSE_S + 10), "--seed", "12", "--no-color",
           "--max-response-time", str(MAX_RESPONSE_S),
           "--generation-database", "none",
           "--report", "json", "--report-json-path", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                          cwd=d)
    (d / "output.txt").write_text(proc.stdout + proc.stderr, encoding="utf-8")
    assert out.exists(), (proc.stdout + proc.stderr)[-3000:]
    rep = dict(json.loads(out.read_text(encoding="utf-8")))
    rep["_output"] = proc.stdout
    rep["_output_path"] = str(d / "output.txt")
    return rep


def _summary(rep: dict[str, Any], types: set[str] | None = None) -> str:
    rows = [f"{f['type']} ({f['code']}) x{f['count']} in {', '.join(f['operations'][:4])}"
            for f in rep["failures"] if types is None or f["type"] in types]
    return "; ".join(rows) + f" -- full output: {rep['_output_path']}"


@pytest.mark.timeout(RUN_TIMEOUT_S + 120)
def test_schemathesis_finds_no_server_error(report: dict[str, Any]) -> None:
    assert report["complete"] and report["operations"]["tested"] >= 15, report["operations"]
    assert report["test_cases"]["generated"] > 100
    server = [f for f in report["failures"] if f["type"] == "ServerError"]
    assert not server, _summary(report, {"ServerError"})


@pytest.mark.timeout(RUN_TIMEOUT_S + 120)
def test_schemathesis_checks_find_nothing_else(report: dict[str, Any]) -> None:
    other = {f["type"] for f in report["failures"]
             if f["code"] not in RELAXED and f["type"] != "ServerError"}
    assert not other, _summary(report, other)
