"""``POST /api/scale``: the scaling ``beac scale`` prints, as JSON (made in a render
worker)."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
from fastapi.testclient import TestClient

from beac.api.app import create_app
from beac.api.settings import ServerSettings


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    app = create_app(ServerSettings(store_dir=str(tmp_path_factory.mktemp("store"))))
    with TestClient(app, base_url="http://127.0.0.1") as c:
        yield c


def test_scale_route_gives_the_scaling_the_closed_form_needs(client: TestClient) -> None:
    # ξ0 = 2 ft: ξ' peaks near 2 ft x 2π/s (about 60 V at 0.2 ft/s/V); under 30 V
    # that is 0.5 ft/s/V from the 1-2-5 series
    r = client.post("/api/scale", json={"patch": "fig06_mass_spring",
                                        "settings": {"xi0": "2 ft"}, "headroom_v": 30})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["settings"] == {"alpha_xi": "0.1 ft/V", "alpha_xid": "0.5 ft/s/V"}
    t = np.linspace(0.0, 2.0, 200_001)
    wd = math.sqrt((2 * math.pi) ** 2 - 0.04)
    xid = 2.0 * np.exp(-0.2 * t) * (wd + 0.04 / wd) * np.abs(np.sin(wd * t))
    assert body["peaks_v"]["A1"] == pytest.approx(float(xid.max()) / 0.2, rel=1e-4)
    assert "P3" in body["worksheet"]


@pytest.mark.parametrize(("payload", "field"), [
    ({"patch": "fig06_mass_spring", "settings": {"nope": "2 ft"}}, "nope"),
    ({"patch": "fig06_mass_spring", "headroom_v": 90}, "headroom"),
    ({"patch": "no_such_patch"}, "patch"),
])
def test_scale_route_refuses_bad_input_naming_the_field(client: TestClient, payload: dict,
                                                         field: str) -> None:
    r = client.post("/api/scale", json=payload)
    assert 400 <= r.status_code < 500, r.text
    assert field in r.text
