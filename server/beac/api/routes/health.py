"""``/healthz``: cheap, and never behind anything a request can hold up."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from ... import __version__
from ..deps import SessionsDep

router = APIRouter(tags=["health"])


@router.get("/healthz")
async def healthz(sessions: SessionsDep) -> dict[str, Any]:
    return {"status": "ok", "version": __version__, "sessions": len(sessions)}
