"""Jobs as the server and the CLI use them: validate, store, run, read back."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..engine.errors import BeacError
from .executor import make_executor
from .runner import JobRunner
from .spec import Limits, RunJobRequest, SweepRequest, validate_run, validate_sweep
from .store import JobStore


class JobsBusy(BeacError):
    """Too many unfinished jobs: try later."""


class IdempotencyConflict(BeacError):
    """An Idempotency-Key reused with a different request."""


class JobService:
    def __init__(self, store_dir: str | Path, limits: Limits, *, max_active: int = 8,
                 workers: int | None = None, dask: str | None = None) -> None:
        self.store = JobStore(store_dir)
        self.limits = limits
        self.max_active = max_active
        self.runner = JobRunner(self.store, lambda: make_executor(dask, workers))

    def resume(self) -> int:
        """Carry on with the jobs a previous process left unfinished."""
        n = len(self.store.active())
        if n:
            self.runner.wake()
        return n

    def submit(self, req: RunJobRequest | SweepRequest, key: str | None = None
               ) -> tuple[dict[str, Any], bool]:
        v = validate_run(req, self.limits) if isinstance(req, RunJobRequest) \
            else validate_sweep(req, self.limits)
        known = key is not None and self.store.has_key(key)
        if not known and self.store.count_active() >= self.max_active:
            raise JobsBusy(f"{self.max_active} jobs are already queued or running (the cap): "
                           "wait for one to finish or cancel one", field="jobs")
        body = {**v.request, "until_computer_s": v.until}
        try:
            job, created = self.store.create(v.kind, body, v.hash, v.points, key)
        except KeyError:
            raise IdempotencyConflict(f"Idempotency-Key {key!r} was used for a different "
                                      "request; use a new key", field="Idempotency-Key") from None
        if created:
            self.runner.wake()
        return job, created

    def close(self) -> None:
        self.runner.stop()
        self.store.close()
