"""The job store: SQLite (WAL) for jobs and points, result arrays beside it.

A job is a batch run (one point) or a sweep (many).  Every point is written
at submission with status ``pending``; a worker's result is written with one
``UPDATE ... WHERE status != 'done'``, so a point is stored once however often
it is computed (after a crash a point in flight is simply computed again, and
the first stored result wins).  The database survives a SIGKILL: WAL mode with
``synchronous=NORMAL`` loses at most the last transactions, never corrupts,
and a restarted server finds every job not finished and carries on.

Each job keeps the bytes its request, points, results and arrays take (``bytes``), so
that :meth:`JobStore.prune` can hold the store to a size: the oldest finished jobs go
first, and a job still queued or running is never removed.

Layout of the store directory::

    jobs.sqlite3       jobs and points
    runs/<job>.npz     the traces of a run job
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
import threading
import time
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    kind TEXT NOT NULL,               -- 'run' or 'sweep'
    status TEXT NOT NULL,             -- queued, running, done, failed, cancelled
    created REAL NOT NULL,
    updated REAL NOT NULL,
    request TEXT NOT NULL,            -- the validated request, JSON
    request_hash TEXT NOT NULL,
    idempotency_key TEXT UNIQUE,      -- OWNER, newline, KEY: per owner
    n_points INTEGER NOT NULL,
    error TEXT,
    owner TEXT,                       -- who submitted it (opaque; NULL: no key)
    bytes INTEGER NOT NULL DEFAULT 0  -- its request, params, results and arrays
);
CREATE TABLE IF NOT EXISTS points (
    job_id TEXT NOT NULL REFERENCES jobs(id) ON DELETE CASCADE,
    idx INTEGER NOT NULL,
    params TEXT NOT NULL,             -- NAME: VALUE of this point, JSON
    status TEXT NOT NULL,             -- pending, done, failed
    result TEXT,                      -- metrics and state, JSON
    finished REAL,
    PRIMARY KEY (job_id, idx)
);
CREATE INDEX IF NOT EXISTS points_pending ON points(job_id, status);
"""

OWNER_INDEX = "CREATE INDEX IF NOT EXISTS jobs_owner ON jobs(owner, created)"

PRUNE_ROWS = 2_000
"""Points deleted in one transaction when their job is removed (a few milliseconds)."""
PARAMS_READ = 500
"""Points whose parameters one query reads (SQLite caps a statement's bound values)."""
PART_SUFFIX = ".part.npz"
"""How the name of a run's traces being written ends."""
PART_STALE_S = 600.0
"""Age (seconds) past which traces still being written were left by a server killed."""
WAL_LIMIT_BYTES = 8 * 2**20
"""What SQLite's write-ahead log is cut back to after a checkpoint."""

ACTIVE = ("queued", "running")
FINAL = ("done", "failed", "cancelled")


_OWNED = " AND (? IS NULL OR owner = ?)"
"""The owner filter: a None owner (the administrator) sees every job."""


def _scoped(key: str, owner: str | None) -> str:
    """An idempotency key as stored: per owner (an owner never holds a newline)."""
    if owner is not None and (not owner or "\n" in owner):
        raise ValueError("an owner is a non-empty string without a newline")
    return f"{owner or ''}\n{key}"


class JobStore:
    """Jobs and their points in one SQLite file (thread-safe: one lock, one connection)."""

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory).expanduser()
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / "runs").mkdir(exist_ok=True)
        self.path = self.dir / "jobs.sqlite3"
        self._lock = threading.RLock()
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None,
                                   timeout=30.0)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.execute("PRAGMA foreign_keys=ON")
        # the log is cut back to this once it has been written into the database (a prune
        # of a large job would otherwise leave it at its longest for good)
        self._db.execute(f"PRAGMA journal_size_limit={WAL_LIMIT_BYTES}")
        self._db.executescript(SCHEMA)
        self._migrate()
        self._db.execute(OWNER_INDEX)
        self._tidy()

    def _migrate(self) -> None:
        """Bring a database made by an older version up to this schema.

        Jobs got an ``owner``, and idempotency keys became per owner (stored as
        the owner, a newline, the key): the jobs already there had no owner.  Then
        they got ``bytes``, reckoned here for the jobs already there.
        """
        with self._tx() as db:
            cols = {r["name"] for r in db.execute("PRAGMA table_info(jobs)")}
            if "owner" not in cols:
                db.execute("ALTER TABLE jobs ADD COLUMN owner TEXT")
                db.execute("UPDATE jobs SET idempotency_key = char(10) || idempotency_key "
                           "WHERE idempotency_key IS NOT NULL")
            if "bytes" not in cols:
                db.execute("ALTER TABLE jobs ADD COLUMN bytes INTEGER NOT NULL DEFAULT 0")
                db.execute("UPDATE jobs SET bytes = LENGTH(request) + (SELECT COALESCE(SUM("
                           "LENGTH(params) + COALESCE(LENGTH(result), 0)), 0) FROM points "
                           "WHERE job_id = jobs.id)")
                for r in db.execute("SELECT id FROM jobs WHERE kind = 'run'").fetchall():
                    arrays = self.arrays_path(r["id"])
                    if arrays.exists():
                        db.execute("UPDATE jobs SET bytes = bytes + ? WHERE id = ?",
                                   (arrays.stat().st_size, r["id"]))

    def close(self) -> None:
        with self._lock:
            self._db.close()

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    # -- jobs -------------------------------------------------------------------------
    def create(self, kind: str, request: dict[str, Any], request_hash: str,
               points: Sequence[dict[str, Any]], idempotency_key: str | None = None,
               owner: str | None = None) -> tuple[dict[str, Any], bool]:
        """Store a job and its points; with a key the owner already used, that job.

        Returns ``(job, created)``.  A key reused (by the same owner) with a
        different request raises :class:`KeyError`; other owners' keys are theirs.
        """
        now = time.time()
        scoped = None if idempotency_key is None else _scoped(idempotency_key, owner)
        with self._tx() as db:
            if scoped is not None:
                row = db.execute("SELECT * FROM jobs WHERE idempotency_key = ?",
                                 (scoped,)).fetchone()
                if row is not None:
                    if row["request_hash"] != request_hash:
                        raise KeyError(idempotency_key)
                    return self._job(row), False
            jid = uuid.uuid4().hex[:16]
            text = json.dumps(request)
            params = [json.dumps(p) for p in points]
            db.execute("INSERT INTO jobs (id, kind, status, created, updated, request, "
                       "request_hash, idempotency_key, n_points, owner, bytes) "
                       "VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                       (jid, kind, "queued", now, now, text, request_hash,
                        scoped, len(points), owner, len(text) + sum(map(len, params))))
            db.executemany("INSERT INTO points (job_id, idx, params, status) VALUES (?,?,?,?)",
                           [(jid, i, q, "pending") for i, q in enumerate(params)])
            row = db.execute("SELECT * FROM jobs WHERE id = ?", (jid,)).fetchone()
        return self._job(row), True

    def _job(self, row: sqlite3.Row) -> dict[str, Any]:
        job = dict(row)
        job["request"] = json.loads(job["request"])
        if job["idempotency_key"] is not None:
            job["idempotency_key"] = job["idempotency_key"].split("\n", 1)[-1]
        counts = {r["status"]: r["n"] for r in self._db.execute(
            "SELECT status, COUNT(*) AS n FROM points WHERE job_id = ? GROUP BY status",
            (job["id"],))}
        job["n_done"] = counts.get("done", 0)
        job["n_failed"] = counts.get("failed", 0)
        job["n_pending"] = counts.get("pending", 0)
        return job

    def has_key(self, key: str, owner: str | None = None) -> bool:
        """Whether ``owner`` already used the idempotency key ``key``."""
        with self._lock:
            return self._db.execute("SELECT 1 FROM jobs WHERE idempotency_key = ?",
                                    (_scoped(key, owner),)).fetchone() is not None

    def get(self, jid: str, owner: str | None = None) -> dict[str, Any] | None:
        """The job, or None if there is none or (with ``owner``) it is someone else's.

        ``owner=None`` is the administrator's view: every job.
        """
        with self._lock:
            row = self._db.execute("SELECT * FROM jobs WHERE id = ?" + _OWNED, (jid, owner,
                                                                                owner)
                                   ).fetchone()
            return None if row is None else self._job(row)

    def list(self, kind: str | None = None, limit: int = 100, owner: str | None = None
             ) -> list[dict[str, Any]]:
        """The latest jobs (of ``owner`` only, unless it is None)."""
        with self._lock:
            q = ("SELECT * FROM jobs WHERE (? IS NULL OR kind = ?)" + _OWNED
                 + " ORDER BY created DESC LIMIT ?")
            rows = self._db.execute(q, (kind, kind, owner, owner, limit)).fetchall()
            return [self._job(r) for r in rows]

    def active(self) -> list[dict[str, Any]]:
        """Jobs not finished, oldest first (what a restarted server carries on with)."""
        with self._lock:
            rows = self._db.execute("SELECT * FROM jobs WHERE status IN (?, ?) ORDER BY created",
                                    ACTIVE).fetchall()
            return [self._job(r) for r in rows]

    def count_active(self) -> int:
        with self._lock:
            return int(self._db.execute("SELECT COUNT(*) FROM jobs WHERE status IN (?, ?)",
                                        ACTIVE).fetchone()[0])

    def set_status(self, jid: str, status: str, error: str | None = None) -> None:
        with self._tx() as db:
            db.execute("UPDATE jobs SET status = ?, error = COALESCE(?, error), updated = ? "
                       "WHERE id = ? AND status NOT IN ('done', 'failed', 'cancelled')",
                       (status, error, time.time(), jid))

    def cancel(self, jid: str, owner: str | None = None) -> bool:
        """Mark an unfinished job cancelled (one of ``owner``'s, unless it is None);
        returns whether it was."""
        with self._tx() as db:
            cur = db.execute("UPDATE jobs SET status = 'cancelled', updated = ? "
                             "WHERE id = ? AND status IN (?, ?)" + _OWNED,
                             (time.time(), jid, *ACTIVE, owner, owner))
            return cur.rowcount > 0

    # -- points -----------------------------------------------------------------------
    def pending(self, jid: str, limit: int = 1_000_000) -> list[int]:
        """The indices of the job's first ``limit`` points not yet finished, in order."""
        with self._lock:
            rows = self._db.execute("SELECT idx FROM points WHERE job_id = ? AND "
                                    "status = 'pending' ORDER BY idx LIMIT ?",
                                    (jid, limit)).fetchall()
            return [r[0] for r in rows]

    def params(self, jid: str, idxs: Sequence[int]) -> dict[int, dict[str, Any]]:
        """The parameters of the job's points ``idxs``, by index."""
        out: dict[int, dict[str, Any]] = {}
        with self._lock:
            for k in range(0, len(idxs), PARAMS_READ):
                part = list(idxs[k:k + PARAMS_READ])
                rows = self._db.execute(
                    "SELECT idx, params FROM points WHERE job_id = ? AND idx IN "
                    f"({','.join('?' * len(part))})", (jid, *part)).fetchall()
                out.update((r[0], json.loads(r[1])) for r in rows)
        return out

    def store_results(self, jid: str, results: Sequence[tuple[int, str, dict[str, Any]]],
                      arrays: Path | None = None) -> int:
        """Write ``(idx, status, result)`` of finished points; returns how many were new.

        ``arrays`` is a run's traces, written beside the store under another name: they
        are moved to :meth:`arrays_path` with the result, or removed if it is not stored.
        A cancelled (or removed) job's table is frozen: results still in flight when it
        was cancelled are dropped.
        """
        now = time.time()
        try:
            with self._tx() as db:
                row = db.execute("SELECT status FROM jobs WHERE id = ?", (jid,)).fetchone()
                if row is None or row["status"] == "cancelled":
                    return 0
                n = added = 0
                for idx, status, result in results:
                    text = json.dumps(result, default=str)
                    cur = db.execute("UPDATE points SET status = ?, result = ?, finished = ? "
                                     "WHERE job_id = ? AND idx = ? AND status = 'pending'",
                                     (status, text, now, jid, idx))
                    if cur.rowcount:
                        n += 1
                        added += len(text)
                if arrays is not None and n:
                    added += arrays.stat().st_size
                    arrays.replace(self.arrays_path(jid))
                    arrays = None
                db.execute("UPDATE jobs SET updated = ?, bytes = bytes + ? WHERE id = ?",
                           (now, added, jid))
                return n
        finally:
            if arrays is not None:
                arrays.unlink(missing_ok=True)

    def total_bytes(self) -> int:
        """The bytes every job's request, points, results and arrays take."""
        with self._lock:
            return int(self._db.execute("SELECT COALESCE(SUM(bytes), 0) FROM jobs"
                                        ).fetchone()[0])

    def prune(self, keep_bytes: int) -> list[str]:
        """Remove finished jobs, the least recently changed first, until the store holds
        at most ``keep_bytes`` (or none finished is left); returns their ids.

        A job queued or running is never removed, so the store can pass ``keep_bytes`` by
        what those hold.  The jobs go in one transaction (from then on nobody sees them or
        their points), their points after, :data:`PRUNE_ROWS` to a transaction, so that
        the store's lock is never held long and the write-ahead log stays short.  SQLite
        reuses the pages it frees: the file stops growing rather than shrinking.
        """
        gone: list[str] = []
        with self._lock:
            total = self.total_bytes()
            if total <= keep_bytes:
                self._drop_parts()
                return gone
            # the points stay behind the jobs for a moment: not deleted with them
            self._db.execute("PRAGMA foreign_keys=OFF")
            try:
                with self._tx() as db:
                    for r in db.execute("SELECT id, bytes FROM jobs WHERE status IN "
                                        "(?, ?, ?) ORDER BY updated, created", FINAL
                                        ).fetchall():
                        if total <= keep_bytes:
                            break
                        db.execute("DELETE FROM jobs WHERE id = ?", (r["id"],))
                        total -= int(r["bytes"])
                        gone.append(r["id"])
            finally:
                self._db.execute("PRAGMA foreign_keys=ON")
        for jid in gone:
            self.arrays_path(jid).unlink(missing_ok=True)
        self._drop_points(gone)
        self._drop_parts()
        return gone

    def _drop_points(self, jids: Sequence[str]) -> None:
        """Delete the points of jobs no longer in the store, a few rows at a time."""
        for jid in jids:
            while True:
                with self._tx() as db:
                    n = db.execute("DELETE FROM points WHERE job_id = ? AND idx IN (SELECT "
                                   "idx FROM points WHERE job_id = ? LIMIT ?)",
                                   (jid, jid, PRUNE_ROWS)).rowcount
                if n < PRUNE_ROWS:
                    break

    def _tidy(self) -> None:
        """What a server killed mid-way left: the points of jobs a prune had removed, and
        traces it was writing (its job computes its point again)."""
        with self._lock:
            left = [r[0] for r in self._db.execute(
                "SELECT DISTINCT job_id FROM points WHERE job_id NOT IN (SELECT id FROM jobs)")]
        self._drop_points(left)
        self._drop_parts()

    def _drop_parts(self) -> None:
        """Remove traces begun (``*.part.npz``) more than :data:`PART_STALE_S` ago: a
        server writes one in seconds, and moves it into place or removes it."""
        now = time.time()
        for part in (self.dir / "runs").glob("*" + PART_SUFFIX):
            with contextlib.suppress(FileNotFoundError):
                if now - part.stat().st_mtime > PART_STALE_S:
                    part.unlink()

    def points(self, jid: str, owner: str | None = None) -> list[dict[str, Any]]:
        """The job's points in order (none if it is not ``owner``'s, unless that is None)."""
        return self.points_of(jid, owner) or []

    def points_of(self, jid: str, owner: str | None = None) -> list[dict[str, Any]] | None:
        """The job's points in order, or None if there is no such job ``owner`` may see
        (read together: a job removed by :meth:`prune` is not seen without its points)."""
        with self._lock:
            if self._db.execute("SELECT 1 FROM jobs WHERE id = ?" + _OWNED,
                                (jid, owner, owner)).fetchone() is None:
                return None
            rows = self._db.execute("SELECT idx, params, status, result, finished FROM points "
                                    "WHERE job_id = ? AND job_id IN (SELECT id FROM jobs "
                                    "WHERE id = ?" + _OWNED + ") ORDER BY idx",
                                    (jid, jid, owner, owner)).fetchall()
        return [{"idx": r["idx"], "params": json.loads(r["params"]), "status": r["status"],
                 "result": json.loads(r["result"]) if r["result"] else None,
                 "finished": r["finished"]} for r in rows]

    def finish_if_complete(self, jid: str) -> str | None:
        """Mark a job done (or failed) once no point is pending; returns the new status."""
        with self._tx() as db:
            row = db.execute("SELECT status, kind FROM jobs WHERE id = ?", (jid,)).fetchone()
            if row is None or row["status"] in FINAL:
                return None
            left = db.execute("SELECT COUNT(*) FROM points WHERE job_id = ? AND status = "
                              "'pending'", (jid,)).fetchone()[0]
            if left:
                return None
            failed = db.execute("SELECT COUNT(*), MIN(result) FROM points WHERE job_id = ? "
                                "AND status = 'failed'", (jid,)).fetchone()
            status = "failed" if (row["kind"] == "run" and failed[0]) else "done"
            error = json.loads(failed[1]).get("error") if (failed[0] and failed[1]) else None
            db.execute("UPDATE jobs SET status = ?, error = ?, updated = ? WHERE id = ?",
                       (status, error, time.time(), jid))
            return status

    def arrays_path(self, jid: str) -> Path:
        return self.dir / "runs" / f"{jid}.npz"

    def part_path(self, jid: str) -> Path:
        """A new name for a run's traces being written, before :meth:`store_results`
        moves them to :meth:`arrays_path` (:meth:`_drop_parts` finds those left)."""
        return self.dir / "runs" / f"{jid}.{uuid.uuid4().hex[:8]}{PART_SUFFIX}"
