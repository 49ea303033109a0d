"""``/healthz``: cheap, and never behind anything a request can hold up.

It also tells whether the engine's warm-up at start is over (``engine``: ``"warming"``,
then ``"ready"``): until then a first session may wait for the compiled kernel, and the
server's answers may be slower while the kernel loads."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request

from ... import __version__
from ..deps import SessionsDep

router = APIRouter(tags=["health"])


@router.get("/healthz")
async def healthz(request: Request, sessions: SessionsDep) -> dict[str, Any]:
    warm = getattr(request.app.state, "engine_warm", None)
    return {"status": "ok", "version": __version__, "sessions": len(sessions),
            "engine": "ready" if warm is not None and warm.is_set() else "warming"}
