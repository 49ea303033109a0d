"""The job store holds to a size (``BEAC_MAX_STORE_BYTES``): as new jobs come, the oldest
finished ones go, and a job queued or running is never removed.

The bytes the store reckons are checked against SQLite's own ``LENGTH`` of what it holds,
read through a connection of the test's, and the size of the traces' files on disk; the
flood that used to grow the store without bound (submit a sweep, cancel it, again) is
measured by the database file's size.
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from beac.api.app import create_app
from beac.api.settings import ServerSettings
from beac.jobs.store import JobStore

LOCAL = "http://127.0.0.1"


def _held(store_dir: Path) -> dict[str, int]:
    """Bytes per job as SQLite measures its text, plus its traces' file on disk."""
    db = sqlite3.connect(store_dir / "jobs.sqlite3")
    try:
        rows = db.execute("SELECT id, LENGTH(request) + (SELECT COALESCE(SUM(LENGTH(params) "
                          "+ COALESCE(LENGTH(result), 0)), 0) FROM points WHERE job_id = "
                          "jobs.id) FROM jobs").fetchall()
    finally:
        db.close()
    out = {}
    for jid, n in rows:
        arrays = store_dir / "runs" / f"{jid}.npz"
        out[jid] = int(n) + (arrays.stat().st_size if arrays.exists() else 0)
    return out


def _finished(store: JobStore, n_points: int, tag: str, kind: str = "sweep") -> str:
    job, _ = store.create(kind, {"tag": tag}, tag,
                          [{"fuel_energy": 40000.0 + i} for i in range(n_points)])
    store.set_status(job["id"], "running")
    store.store_results(job["id"], [(i, "done", {"frequency_cpm": 1000.0 + i, "tag": tag})
                                    for i in range(n_points)])
    assert store.finish_if_complete(job["id"]) == "done"
    return str(job["id"])


def test_the_store_reckons_its_bytes_and_prunes_the_oldest_finished_first(
        tmp_path: Path) -> None:
    store = JobStore(tmp_path)
    a = _finished(store, 50, "a")
    time.sleep(0.01)
    b = _finished(store, 80, "b")
    time.sleep(0.01)
    c = _finished(store, 20, "c")
    running, _ = store.create("sweep", {"tag": "d"}, "d", [{"P_b0": 250.0}] * 400)
    store.set_status(running["id"], "running")
    held = _held(tmp_path)
    assert store.total_bytes() == sum(held.values())
    assert store.prune(sum(held.values())) == []                 # within: nothing goes
    # room for c and the running job only: a, then b, go (the least recently changed)
    assert store.prune(held[c] + held[running["id"]]) == [a, b]
    assert store.get(a) is None and store.get(b) is None and store.points(a) == []
    assert store.get(c) is not None
    # nothing finished is left to remove: the running job stays, past the cap
    assert store.prune(0) == [c]
    assert [j["id"] for j in store.list()] == [running["id"]]
    assert store.total_bytes() == held[running["id"]] == sum(_held(tmp_path).values())
    store.close()


def test_a_point_stored_again_is_kept_and_reckoned_once(tmp_path: Path) -> None:
    """A batch whose points were partly stored already (run again after a worker died):
    the first results stay, and the store reckons only the new ones' bytes."""
    store = JobStore(tmp_path)
    job, _ = store.create("sweep", {"tag": "again"}, "again",
                          [{"fuel_energy": 40000.0 + i} for i in range(15)])
    jid = job["id"]
    assert store.store_results(jid, [(i, "done", {"run": 1, "i": i}) for i in range(10)]) == 10
    assert store.store_results(jid, [(i, "done", {"run": 2, "pad": "x" * i})
                                     for i in range(5, 15)]) == 5
    assert [p["result"]["run"] for p in store.points(jid)] == [1] * 10 + [2] * 5
    assert store.total_bytes() == sum(_held(tmp_path).values())
    store.close()


def test_a_store_from_before_the_reckoning_is_reckoned_when_opened(tmp_path: Path) -> None:
    store = JobStore(tmp_path)
    jid = _finished(store, 1, "old", kind="run")
    store.close()
    db = sqlite3.connect(tmp_path / "jobs.sqlite3")
    db.execute("ALTER TABLE jobs DROP COLUMN bytes")        # the schema before
    db.commit()
    db.close()
    (tmp_path / "runs" / f"{jid}.npz").write_bytes(b"\0" * 1234)
    store = JobStore(tmp_path)
    assert store.total_bytes() == _held(tmp_path)[jid] > 1234
    store.close()


@pytest.fixture()
def capped(tmp_path: Path) -> Iterator[TestClient]:
    cfg = ServerSettings(store_dir=tmp_path, max_sweep_points=20_000, max_active_jobs=2,
                         max_store_bytes=1 << 20)
    with TestClient(create_app(cfg), base_url=LOCAL) as c:
        yield c


def test_a_flood_of_cancelled_sweeps_stays_within_the_cap(capped: TestClient,
                                                          tmp_path: Path) -> None:
    """Forty sweeps of 10,000 points, each cancelled as soon as it is queued: without a cap
    the store grew by every one of them (about 1 MB of rows each)."""
    grid = {"fuel_energy": {"start": 30000, "stop": 60000, "count": 100},
            "P_b0": {"start": 250, "stop": 330, "count": 100}}
    ids = []
    db = tmp_path / "jobs.sqlite3"

    def on_disk() -> int:
        return sum(p.stat().st_size for p in (db, db.with_name(db.name + "-wal"))
                   if p.exists())

    for k in range(40):
        if k == 10:
            at_ten = on_disk()
        r = capped.post("/api/sweeps", json={"patch": "pescara", "until_real": 1,
                                             "grid": grid})
        assert r.status_code == 202, r.text
        ids.append(r.json()["id"])
        assert capped.delete(f"/api/sweeps/{ids[-1]}").status_code == 200
    jobs = capped.app.state.jobs  # type: ignore[attr-defined]
    held = _held(tmp_path)
    one = max(held.values())
    assert one > 300_000                            # each sweep's rows are a third of the cap
    # what is left: within the cap, plus the last one (added after its submission pruned)
    assert sum(held.values()) <= (1 << 20) + one
    assert jobs.store.total_bytes() == sum(held.values())
    assert ids[-1] in held and ids[0] not in held
    assert capped.get(f"/api/sweeps/{ids[0]}").status_code == 404
    last = capped.get(f"/api/sweeps/{ids[-1]}").json()
    assert last["status"] == "cancelled" and last["n_points"] == 10_000
    # SQLite reuses the pages it freed: thirty sweeps more, and the files did not grow by
    # one sweep's rows (each of them takes about twice its bytes on disk, with its index)
    assert on_disk() - at_ten < one, (at_ten, on_disk(), one)


def test_a_runs_traces_are_counted_and_go_with_it(capped: TestClient, tmp_path: Path) -> None:
    jobs = capped.app.state.jobs  # type: ignore[attr-defined]
    body = {"patch": "fig06_mass_spring", "until": 20}
    first = capped.post("/api/runs", json=body).json()["id"]
    assert capped.get(f"/api/runs/{first}", params={"wait": 60}).json()["status"] == "done"
    arrays = tmp_path / "runs" / f"{first}.npz"
    assert arrays.stat().st_size > 1000
    assert jobs.store.total_bytes() == sum(_held(tmp_path).values())
    assert capped.get(f"/api/runs/{first}/result.npz").status_code == 200
    # the traces were written under another name and moved in with the result
    assert [p.name for p in (tmp_path / "runs").iterdir()] == [arrays.name]
    jobs.max_store_bytes = 0                    # every finished job is past the cap
    second = capped.post("/api/runs", json=body).json()["id"]
    assert not arrays.exists() and capped.get(f"/api/runs/{first}").status_code == 404
    assert capped.get(f"/api/runs/{second}", params={"wait": 60}).json()["status"] == "done"
    assert (tmp_path / "runs" / f"{second}.npz").exists()


def test_a_job_removed_while_it_is_read_is_a_404(capped: TestClient, tmp_path: Path) -> None:
    """A request that found the job a moment ago and then reads its points or traces
    after a prune removed it (the store and the file read apart) gets 404, not 500."""
    jobs = capped.app.state.jobs  # type: ignore[attr-defined]
    jid = capped.post("/api/runs", json={"patch": "fig06_mass_spring", "until": 5}).json()["id"]
    assert capped.get(f"/api/runs/{jid}", params={"wait": 60}).json()["status"] == "done"
    npz = capped.get(f"/api/runs/{jid}/result.npz")
    arrays = tmp_path / "runs" / f"{jid}.npz"
    assert npz.status_code == 200 and npz.content == arrays.read_bytes()
    assert npz.headers["content-length"] == str(arrays.stat().st_size)
    arrays.unlink()                           # the traces gone, the job not yet
    for what in ("result.npz", "result.csv", "result.json"):
        r = capped.get(f"/api/runs/{jid}/{what}")
        assert r.status_code == 404 and r.json()["detail"] == f"no run '{jid}'", what
    assert jobs.store.points_of(jid) is not None
    jobs.store.prune(0)
    assert jobs.store.points_of(jid) is None and jobs.points(jid) is None
    assert capped.get(f"/api/runs/{jid}").status_code == 404


def test_a_store_left_by_a_killed_server_is_tidied_when_opened(tmp_path: Path) -> None:
    """A prune cut short leaves points whose job is gone; a run's traces being written
    leave a ``.part.npz``.  Opening the store removes both (a part only once it is older
    than any write takes)."""
    import os

    from beac.jobs import store as store_mod
    store = JobStore(tmp_path)
    kept = _finished(store, 10, "kept")
    cut = _finished(store, 3000, "cut")
    store.close()
    db = sqlite3.connect(tmp_path / "jobs.sqlite3")
    db.execute("PRAGMA foreign_keys=OFF")
    db.execute("DELETE FROM jobs WHERE id = ?", (cut,))              # its points stay
    db.commit()
    assert db.execute("SELECT COUNT(*) FROM points WHERE job_id = ?", (cut,)).fetchone()[0] \
        == 3000
    db.close()
    stale = tmp_path / "runs" / "abc.1234.part.npz"
    fresh = tmp_path / "runs" / "def.5678.part.npz"
    for part in (stale, fresh):
        part.write_bytes(b"\0" * 100)
    old = time.time() - store_mod.PART_STALE_S - 60
    os.utime(stale, (old, old))
    store = JobStore(tmp_path)
    db = sqlite3.connect(tmp_path / "jobs.sqlite3")
    assert db.execute("SELECT COUNT(*) FROM points WHERE job_id = ?", (cut,)).fetchone()[0] == 0
    assert db.execute("SELECT COUNT(*) FROM points WHERE job_id = ?", (kept,)).fetchone()[0] \
        == 10
    db.close()
    assert not stale.exists() and fresh.exists()
    store.close()


def test_pruning_a_large_job_leaves_the_write_ahead_log_short(tmp_path: Path) -> None:
    """Removing a job of 20,000 points (about 9 MB of rows) in one transaction grew the
    log by more than the job and left it so; in chunks, and cut back after a checkpoint,
    it stays within SQLite's limit set here."""
    from beac.jobs import store as store_mod
    store = JobStore(tmp_path)
    n = 20_000
    job, _ = store.create("sweep", {"big": True}, "big",
                          [{"fuel_energy": 30000.0 + i, "P_b0": 250.0 + i % 97}
                           for i in range(n)])
    store.set_status(job["id"], "running")
    filler = "x" * 400
    for a in range(0, n, 2000):
        store.store_results(job["id"], [(i, "done", {"frequency_cpm": 1000.0 + i,
                                                     "note": filler})
                                        for i in range(a, a + 2000)])
    assert store.finish_if_complete(job["id"]) == "done"
    size = store.total_bytes()
    assert size > 8_000_000
    assert store.prune(0) == [job["id"]]
    for k in range(3):                              # later writes: the log starts over
        _finished(store, 1, f"after-{k}")
    wal = tmp_path / "jobs.sqlite3-wal"
    assert wal.stat().st_size <= store_mod.WAL_LIMIT_BYTES + 2**20, wal.stat().st_size
    store.close()
