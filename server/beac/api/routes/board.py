"""The patch board: a patch described as a circuit diagram for the console.

The console draws the running patch with the thesis's computing-element symbols and
lays it out with elkjs (served here from ``node_modules``: nothing comes from a CDN).
What the drawing needs is :func:`beac.report.board.describe` (a report draws the same
board as a figure).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse

from ...report.board import ELK_JS, describe
from ..schemas import errors
from .patches import runnable

router = APIRouter(tags=["patches"])


@router.get("/vendor/elk.bundled.js", include_in_schema=False)
def elk_js() -> FileResponse:
    """elkjs from npm (``npm ci``): the board's layout engine, served from here."""
    path = ELK_JS
    if not path.is_file():
        raise HTTPException(404, "elkjs is not installed: run 'npm ci' at the top of the "
                                 "checkout (make console does)")
    return FileResponse(path, media_type="text/javascript",
                        headers={"Cache-Control": "public, max-age=86400"})


@lru_cache(maxsize=64)
def _board(patch_id: str) -> dict[str, Any]:
    return describe(runnable(patch_id))


@router.get("/api/board/{patch_id}", responses=errors(404))
def board(patch_id: str) -> dict[str, Any]:
    """What the patch board draws: elements, wires with gains and pots, relay links,
    sub-circuits, teaching notes and layout hints."""
    return _board(patch_id)
