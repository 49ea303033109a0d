"""Item 8: an include resolves only inside the patch library; a path to any other .toml
file on the machine (absolute or relative to the server's directory) is refused and its
content is not echoed."""

from __future__ import annotations

import json
import os
from pathlib import Path

import httpx
import pytest
from secutil import Server, healthz_watch

pytestmark = pytest.mark.timeout(60)

SECRET_KEY = "deploy_secret_key_5f1c9a"
SECRET_VALUE = "hunter2-7d0e3b"


@pytest.fixture(scope="module")
def secret_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("outside-library")
    f = d / "credentials.toml"
    f.write_text(f'[patch]\ntitle = "{SECRET_VALUE}"\n\n[parameters]\n'
                 f'{SECRET_KEY} = {{ value = "1", meaning = "{SECRET_VALUE}" }}\n'
                 f'[elements.{SECRET_KEY}]\ntype = "summer"\n', encoding="utf-8")
    return f


def _including(ref: str) -> str:
    return ('[patch]\ntitle = "probe"\n\n[include.probe]\n'
            f'patch = {json.dumps(ref)}\n\n[elements.A1]\ntype = "summer"\n'
            'inputs = [{ from = "A1" }]\n')


@pytest.mark.parametrize("how", ["absolute", "cwd-relative", "absolute, no suffix",
                                 "library-relative escape"])
def test_include_outside_the_library_is_refused(server: Server, secret_file: Path,
                                                how: str) -> None:
    # beac serve runs in this process's directory (running_server does not change it)
    ref = {"absolute": str(secret_file),
           "cwd-relative": os.path.relpath(secret_file, Path.cwd()),
           "absolute, no suffix": str(secret_file.with_suffix("")),
           "library-relative escape": "../pyproject"}[how]
    with healthz_watch(server):
        r = httpx.post(f"{server.http}/api/runs", timeout=15,
                       json={"patch_text": _including(ref), "until": 1})
    assert 400 <= r.status_code < 500, f"include {ref!r}: {r.status_code} {r.text[:300]}"
    for secret in (SECRET_KEY, SECRET_VALUE, "setuptools", "beac-console"):
        assert secret not in r.text, f"include {ref!r} echoed {secret!r}: {r.text[:300]}"
