"""Shared helpers: run a patch and read its channels in physical units."""

from __future__ import annotations

import numpy as np
import pytest

from beac.analysis.runs import RunResult, run_patch


def run(patch: str, until: float, **kw: object) -> RunResult:
    return run_patch(patch, until=until, **kw)  # type: ignore[arg-type]


def channel(res: RunResult, name: str) -> np.ndarray:
    return res.channel(name)


@pytest.fixture(scope="session")
def stroke_omega() -> float:
    """The artificial stroke runs at exactly 1 Hz (fig11_artificial_stroke)."""
    return 2.0 * np.pi
