"""Tests of the built image, run by ``.ci/image.sh`` once it has built one.

They start containers with podman and so need the image named by ``BEAC_TEST_IMAGE``
and podman's configuration that the script sets up; ``make test`` does not collect them
(it builds no image).  The helpers are in ``podmanlib``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

# the helpers import as ``podmanlib`` under any of pytest's import modes
sys.path.insert(0, str(Path(__file__).parent))
from podmanlib import FIGURES, IMAGE, image, volume  # noqa: E402, F401  (fixtures)

if not IMAGE:
    collect_ignore_glob = ["test_*.py"]


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if FIGURES:
        terminalreporter.section("deploy figures")
        for line in FIGURES:
            terminalreporter.write_line(line)
