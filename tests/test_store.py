"""The store suite, run on both stores: SQLite (one file) and PostgreSQL (a real server).

Replicas are stores opened on one database with their own ids. Which replica is alive is told by
the stale limit each recovery is given: 0 s takes every other replica for dead, an hour takes a
replica that beat a moment ago for alive, so no test waits on a clock.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import psycopg
import pytest

from service.store import (
    MAX_ATTEMPTS,
    PostgresStore,
    SQLiteStore,
    Store,
    StoreIntegrityError,
    open_store,
)
from service.store.postgres import upgrade_schema

OpenReplica = Callable[[str], Store]
ALIVE_S, DEAD_S = 3600.0, 0.0
#: The newest Alembic revision of the Postgres schema.
HEAD = "0002"


@pytest.fixture(params=["sqlite", "postgres"])
def replica(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[OpenReplica]:
    """Open replicas (stores with ids of their own) on one fresh database of each kind."""
    opened: list[Store] = []
    if request.param == "postgres":
        url = request.getfixturevalue("postgres_url")

        def open_replica(name: str) -> Store:
            opened.append(PostgresStore(url, replica_id=name, pool_size=12))
            return opened[-1]
    else:

        def open_replica(name: str) -> Store:
            opened.append(SQLiteStore(tmp_path / "lowobs.sqlite3", replica_id=name))
            return opened[-1]

    yield open_replica
    for store in opened:
        store.close()


def test_jobs_keep_what_was_written(replica: OpenReplica) -> None:
    store = replica("a")
    first = store.create_job({"legs": [1.5, {"n": None}], "name": "ü"})
    second = store.create_job({})
    assert store.get_job(first.id) == first
    assert store.get_job("nope") is None
    store.update_job(first.id, progress={"leg": 2}, error="e", solver_output="x" * 70_000)
    job = store.get_job(first.id)
    assert job is not None and job.progress == {"leg": 2} and job.error == "e"
    assert job.solver_output == "x" * 70_000 and job.scenario["legs"] == [1.5, {"n": None}]
    assert [j.id for j in store.jobs_with_status("queued")] == [first.id, second.id]
    assert store.queued_job_ids(second.created_at + 1) == [first.id, second.id]
    assert store.queued_job_ids(second.created_at) == [first.id]
    with pytest.raises(ValueError, match=r"jobs: unknown field\(s\) \['colour'\]"):
        store.update_job(first.id, colour="red")


def test_uploads_live_missions_updates_and_tracks_round_trip(replica: OpenReplica) -> None:
    store = replica("a")
    job = store.create_job({})
    upload = store.create_upload(job.id, {"connection": "udpout:127.0.0.1:1"})
    assert upload.owner == "a" and upload.progress == {}
    store.update_upload(upload.id, status="running", progress={"stage": "mission", "done": 3})
    assert store.uploads_of(job.id)[0].progress == {"stage": "mission", "done": 3}
    mission = store.create_live_mission(job.id, {"connection": "c"}, {"legs": []})
    assert store.get_live_mission(mission.id) == mission and mission.owner == "a"
    store.update_live_mission(mission.id, status="flying", in_force={"items": [1, 2]})
    assert [m.id for m in store.live_missions_with_status("flying")] == [mission.id]
    update = store.create_live_update(mission.id, {"radars": []})
    store.update_live_update(update.id, status="applied", record={"spliced": True})
    (stored,) = store.live_updates_of(mission.id)
    assert stored.status == "applied" and stored.record == {"spliced": True}
    rows = [(float(i), i * 2.0, 0.5, -0.25, 0.1, 0.0, i, None if i else 3.5) for i in range(5)]
    store.append_flown(mission.id, rows[:2])
    store.append_flown(mission.id, rows[2:])
    store.append_flown(mission.id, [])
    assert store.flown_of(mission.id) == rows


def test_a_queued_job_is_claimed_once(replica: OpenReplica) -> None:
    a, b = replica("a"), replica("b")
    job = a.create_job({})
    claimed = b.claim_job(job.id)
    assert claimed is not None and claimed.status == "running" and claimed.owner == "b"
    assert claimed.attempts == 1 and claimed.started_at is not None
    assert a.claim_job(job.id) is None and b.claim_job(job.id) is None
    cancelled = a.create_job({})
    assert a.cancel_job(cancelled.id) == "cancelled"
    assert b.claim_job(cancelled.id) is None


def test_replicas_racing_for_jobs_each_get_different_ones(replica: OpenReplica) -> None:
    """Eight threads on each of two replicas claim 60 jobs at once: each job exactly once."""
    a, b = replica("a"), replica("b")
    ids = [a.create_job({"n": n}).id for n in range(60)]
    start = threading.Barrier(16)

    def claim_all(store: Store) -> list[str]:
        start.wait()
        return [i for i in ids if store.claim_job(i) is not None]

    with ThreadPoolExecutor(16) as threads:
        won = list(threads.map(claim_all, [a, b] * 8))
    flat = [i for claims in won for i in claims]
    assert sorted(flat) == sorted(ids)  # none twice, none left
    for i in ids:
        job = a.get_job(i)
        assert job is not None and job.attempts == 1


def test_only_the_replica_running_a_job_finishes_it(replica: OpenReplica) -> None:
    a, b = replica("a"), replica("b")
    job = a.create_job({})
    assert a.claim_job(job.id) is not None
    assert not b.finish_job(job.id, "succeeded", {"legs": []}, None)
    assert a.finish_job(job.id, "succeeded", {"legs": []}, None)
    done = b.get_job(job.id)
    assert done is not None and done.status == "succeeded" and done.result == {"legs": []}
    assert not a.finish_job(job.id, "failed", None, "late")  # a final job stays as it ended


def test_a_cancel_cancels_a_queued_job_and_asks_the_runner_of_a_running_one(
    replica: OpenReplica,
) -> None:
    a, b = replica("a"), replica("b")
    queued, running = a.create_job({}), a.create_job({})
    assert a.claim_job(running.id) is not None
    assert b.cancel_job(queued.id) == "cancelled"
    cancelled = b.get_job(queued.id)
    assert cancelled is not None and cancelled.status == "cancelled" and cancelled.error
    assert b.cancel_job(running.id) == "requested"
    assert a.cancel_requests() == [running.id] and b.cancel_requests() == []
    assert b.cancel_job(queued.id) is None  # already final


def test_a_stopped_replicas_jobs_are_requeued_once_then_failed(replica: OpenReplica) -> None:
    a, b, c = replica("a"), replica("b"), replica("c")
    job = a.create_job({})
    assert a.claim_job(job.id) is not None
    a.update_job(job.id, progress={"leg": 3})
    a.heartbeat()
    nothing = b.recover(ALIVE_S)
    assert nothing.requeued == nothing.failed == []  # a beats: its job is its own
    a.leave()
    assert b.recover(ALIVE_S).requeued == [job.id]  # a left: taken at once
    requeued = b.get_job(job.id)
    assert requeued is not None and requeued.status == "queued"
    assert requeued.owner is None and requeued.progress == {}
    second = b.claim_job(job.id)
    assert second is not None and second.attempts == MAX_ATTEMPTS == 2
    b.heartbeat()
    recovery = c.recover(DEAD_S)  # b silent: dead
    assert recovery.failed == [job.id] and recovery.requeued == []
    failed = c.get_job(job.id)
    assert failed is not None and failed.status == "failed"
    assert failed.error == "interrupted by a restart 2 times; not retried"


def test_replicas_recovering_at_once_share_the_jobs_and_take_none_twice(
    replica: OpenReplica,
) -> None:
    dead = replica("dead")
    ids = [dead.create_job({"n": n}).id for n in range(40)]
    for i in ids:
        assert dead.claim_job(i) is not None
    survivors = [replica(f"r{n}") for n in range(4)]
    start = threading.Barrier(len(survivors))

    def recover(store: Store) -> list[str]:
        start.wait()
        return store.recover(DEAD_S).requeued

    with ThreadPoolExecutor(len(survivors)) as threads:
        taken = list(threads.map(recover, survivors))
    flat = [i for t in taken for i in t]
    assert sorted(flat) == sorted(ids)
    assert {j.id for j in dead.jobs_with_status("queued")} == set(ids)


def test_only_a_stopped_replicas_uploads_fail_and_live_missions_move(
    replica: OpenReplica,
) -> None:
    a, b, c = replica("a"), replica("b"), replica("c")
    job = a.create_job({})
    kept, lost = a.create_upload(job.id, {}), b.create_upload(job.id, {})
    flying = b.create_live_mission(job.id, {}, {})
    b.update_live_mission(flying.id, status="flying")
    ended = b.create_live_mission(job.id, {}, {})
    b.update_live_mission(ended.id, status="complete")
    a.heartbeat()
    b.heartbeat()
    assert c.recover(ALIVE_S).uploads_failed == []
    assert c.claim_live_missions(ALIVE_S) == []
    b.leave()
    assert c.recover(ALIVE_S).uploads_failed == [lost.id]
    failed = c.get_upload(lost.id)
    assert failed is not None and failed.status == "failed" and "read it back" in str(failed.error)
    still = c.get_upload(kept.id)
    assert still is not None and still.status == "queued"
    (taken,) = c.claim_live_missions(ALIVE_S)
    assert taken.id == flying.id and taken.owner == "c"
    c.heartbeat()
    assert a.claim_live_missions(ALIVE_S) == []  # c holds it now, and beats


def test_a_batch_keeps_its_rows_is_claimed_once_and_resumes_after_its_replica_stops(
    replica: OpenReplica,
) -> None:
    a, b = replica("a"), replica("b")
    batch = a.create_batch({"scenario": {"name": "s"}, "variations": {"count": 3}})
    assert a.get_batch(batch.id) == batch and batch.status == "queued"
    claimed = a.claim_batch(batch.id)
    assert claimed is not None and claimed.owner == "a" and claimed.started_at is not None
    assert b.claim_batch(batch.id) is None
    a.add_batch_row(batch.id, 2, {"variant": 2, "x": [1.5]})
    a.add_batch_row(batch.id, 0, {"variant": 0})
    a.add_batch_row(batch.id, 0, {"variant": 0, "again": True})  # a second of one: ignored
    assert a.batch_rows(batch.id) == [{"variant": 0}, {"variant": 2, "x": [1.5]}]
    a.update_batch(batch.id, progress={"done": 2, "total": 3}, nominal_plan={"legs": []})
    assert b.cancel_batch(batch.id) == "requested"
    flagged = a.get_batch(batch.id)
    assert flagged is not None and flagged.cancel_requested and flagged.progress["done"] == 2
    a.update_batch(batch.id, cancel_requested=False)
    a.leave()
    assert b.recover(ALIVE_S).batches_requeued == [batch.id]
    resumed = b.claim_batch(batch.id)
    assert resumed is not None and resumed.owner == "b"
    assert resumed.started_at == claimed.started_at and len(b.batch_rows(batch.id)) == 2
    queued = b.create_batch({})
    assert a.cancel_batch(queued.id) == "cancelled"
    assert [x.id for x in b.batches_with_status("cancelled")] == [queued.id]


def test_open_store_takes_postgres_and_sqlite_urls_and_names_a_wrong_one(tmp_path: Path) -> None:
    store = open_store(f"sqlite:///{tmp_path}/elsewhere/db.sqlite3", tmp_path / "default")
    assert isinstance(store, SQLiteStore) and store.path == tmp_path / "elsewhere/db.sqlite3"
    store.close()
    with pytest.raises(ValueError, match="database_url: got a 'mysql' URL; expected postgresql"):
        open_store("mysql://x@y/z", tmp_path / "default")


def test_postgres_schema_is_alembics_head_migrated_once_by_replicas_starting_together(
    postgres_url: str,
) -> None:
    start = threading.Barrier(6)

    def start_replica(n: int) -> PostgresStore:
        start.wait()
        return PostgresStore(postgres_url, replica_id=f"r{n}", pool_size=2)

    with ThreadPoolExecutor(6) as threads:
        stores = list(threads.map(start_replica, range(6)))
    assert {s.revision for s in stores} == {HEAD}
    assert len({s.store_id for s in stores}) == 1  # one store, whoever started first
    assert stores[0].describe().endswith(f"/{postgres_url.rsplit('/', 1)[1]} at revision {HEAD}")
    for store in stores:
        store.close()
    with psycopg.connect(postgres_url) as connection:
        (version,) = connection.execute("SELECT version_num FROM alembic_version").fetchone() or ()
        assert version == HEAD


def test_a_postgres_store_from_a_newer_lowobs_is_refused(postgres_url: str) -> None:
    upgrade_schema(postgres_url)
    with psycopg.connect(postgres_url) as connection:
        connection.execute("UPDATE alembic_version SET version_num = '0099'")
    with pytest.raises(StoreIntegrityError, match="schema revision '0099', this lowobs knows up"):
        PostgresStore(postgres_url)


def test_lowobs_db_upgrade_migrates_the_store_the_settings_name(
    postgres_url: str, tmp_path: Path
) -> None:
    def upgrade(**env: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "service.cli", "db", "upgrade"],
            env={**os.environ, "LOWOBS_DATA_DIR": str(tmp_path), **env},
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip

    done = upgrade(LOWOBS_DATABASE_URL=postgres_url)
    database = postgres_url.rsplit("/", 1)[1]
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().endswith(f":{postgres_url.rsplit(':', 1)[1].split('/')[0]}/"
                                        f"{database} at revision {HEAD}")  # fmt: skip
    with psycopg.connect(postgres_url) as connection:
        tables = {r[0] for r in connection.execute(
            "SELECT tablename FROM pg_tables WHERE schemaname = 'public'"
        )}  # fmt: skip
    assert {"jobs", "uploads", "live_missions", "replicas", "alembic_version"} <= tables
    local = upgrade()
    assert local.returncode == 0, local.stderr
    assert local.stdout.strip() == (
        f"lowobs db upgrade: SQLite {tmp_path / 'lowobs.sqlite3'} at schema version 6"
    )
    (tmp_path / "lowobs.sqlite3").write_bytes(b"")  # emptied: the marker says a store lived here
    refused = upgrade()
    assert refused.returncode == 2 and "LOWOBS_NEW_STORE=1" in refused.stderr
