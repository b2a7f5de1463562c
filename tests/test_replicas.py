"""Two API replicas (``lowobs serve`` processes) sharing one real PostgreSQL store.

A job posted to one is seen, cancelled and recovered from the other; a replica killed with
SIGKILL has its jobs finished by the survivor; both stopped and started again at once finish
every job. "Run twice" is counted where it would show: each start of a job is one claim, which
adds one to ``attempts``, so the attempts of all jobs must add up to the jobs plus those that
were interrupted, and no more.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack, contextmanager, suppress
from pathlib import Path
from typing import Any

import httpx
import psycopg
import pytest

from planner.scenario import load_scenario
from tests.conftest import AUTH, poll_status, served

#: Short, so a killed replica is taken for dead within the test's patience.
STALE_S = "3"
FINAL = {"succeeded", "failed", "cancelled", "timed_out"}


@contextmanager
def replicas(url: str, root: Path, n: int = 2) -> Iterator[list[httpx.Client]]:
    """Start ``n`` replicas on the store ``url`` at once; SIGTERM them all at once at the end."""
    servers = []
    for i in range(n):
        folder = root / f"replica-{i}-{time.monotonic_ns()}"
        folder.mkdir()
        servers.append(served(folder, LOWOBS_DATABASE_URL=url, LOWOBS_REPLICA_STALE_S=STALE_S))
    with ExitStack() as stack, ThreadPoolExecutor(n) as threads:
        starting = [threads.submit(server.__enter__) for server in servers]
        clients = []
        for server, started in zip(servers, starting, strict=True):
            clients.append(started.result())
            stack.push(server.__exit__)
        yield clients
        for client in clients:  # the stack then waits for each; they stop together
            pid = int(client.headers["X-Test-Pid"])
            with suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)


def replica_id(client: httpx.Client) -> str:
    body: dict[str, Any] = client.get("/readyz").json()
    return str(body["replica"])


def post(client: httpx.Client, scenario: dict[str, Any]) -> str:
    response = client.post("/v1/plans", json=scenario, headers=AUTH)
    assert response.status_code == 202, response.text
    return str(response.json()["id"])


def running_on(url: str, replica: str) -> set[str]:
    """The jobs the store says ``replica`` is running (read with the replica dead or stopped)."""
    with psycopg.connect(url) as connection:
        rows = connection.execute(
            "SELECT id FROM jobs WHERE status = 'running' AND owner = %s", (replica,)
        ).fetchall()
    return {row[0] for row in rows}


def wait_all(client: httpx.Client, ids: list[str], timeout_s: float) -> list[dict[str, Any]]:
    deadline = time.monotonic() + timeout_s
    return [
        poll_status(client, f"/v1/plans/{i}", FINAL, max(1.0, deadline - time.monotonic()))
        for i in ids
    ]


@pytest.fixture(scope="module")
def fig9() -> dict[str, Any]:
    return load_scenario("fig9").model_dump(mode="json")


def test_a_job_posted_to_one_replica_is_seen_and_cancelled_from_the_other(
    postgres_url: str, tmp_path: Path, fig9: dict[str, Any]
) -> None:
    fig7 = load_scenario("fig7").model_dump(mode="json")
    with replicas(postgres_url, tmp_path) as (a, b):
        assert replica_id(a) != replica_id(b)
        done = post(a, fig7)
        job = poll_status(b, f"/v1/plans/{done}", FINAL, 60)
        assert job["status"] == "succeeded" and job["replica"] in (replica_id(a), replica_id(b))
        assert job["result"]["legs"]
        # A long job (fig9 there and back, 12 legs): cancelled through the replica not running
        # it (an idle replica may take a job queued on a busy one), stopped by the one that is.
        back = [{**p, "name": f"{p['name']}'"} for p in reversed(fig9["route"][:-1])]
        running = post(a, {**fig9, "route": [*fig9["route"], *back]})
        seen = poll_status(b, f"/v1/plans/{running}", {"running", *FINAL}, 30)
        assert seen["status"] == "running"
        runner, other = (a, b) if seen["replica"] == replica_id(a) else (b, a)
        asked = other.delete(f"/v1/plans/{running}", headers=AUTH)
        assert asked.status_code == 200 and asked.json()["cancel_requested"] is True
        cancelled = poll_status(runner, f"/v1/plans/{running}", FINAL, 30)
        assert cancelled["status"] == "cancelled", cancelled
        assert cancelled["finished_at"] - asked.json()["started_at"] > 0


def test_a_replica_killed_mid_job_has_its_jobs_finished_by_the_other(
    postgres_url: str, tmp_path: Path, fig9: dict[str, Any]
) -> None:
    with replicas(postgres_url, tmp_path) as (a, b):
        killed = replica_id(a)
        ids = [post(a, fig9) for _ in range(4)]
        poll_status(a, f"/v1/plans/{ids[0]}", {"running"}, 30)
        os.kill(int(a.headers["X-Test-Pid"]), signal.SIGKILL)
        interrupted = running_on(postgres_url, killed)
        assert interrupted, "the killed replica was running nothing"
        jobs = wait_all(b, ids, 180)
        assert [j["status"] for j in jobs] == ["succeeded"] * len(ids), jobs
        assert {j["replica"] for j in jobs if j["id"] in interrupted} == {replica_id(b)}
        attempts = {j["id"]: j["attempts"] for j in jobs}
        # Interrupted jobs were started twice, the others once: none lost, none run twice.
        assert attempts == {i: 2 if i in interrupted else 1 for i in ids}


def test_both_replicas_stopped_and_started_at_once_finish_every_job_once(
    postgres_url: str, tmp_path: Path, fig9: dict[str, Any]
) -> None:
    with replicas(postgres_url, tmp_path) as (a, b):
        first = replica_id(a), replica_id(b)
        ids = [post(client, fig9) for client in (a, b, a, b, a, b)]
        for client, job_id in ((a, ids[0]), (b, ids[1])):
            poll_status(client, f"/v1/plans/{job_id}", {"running"}, 30)
    # Both stopped (SIGTERM, their running jobs left running): what they held, from the store.
    interrupted = running_on(postgres_url, first[0]) | running_on(postgres_url, first[1])
    assert interrupted
    with replicas(postgres_url, tmp_path) as (c, d):
        jobs = wait_all(c, ids, 240)
        assert [j["status"] for j in jobs] == ["succeeded"] * len(ids), jobs
        attempts = {j["id"]: j["attempts"] for j in jobs}
        assert attempts == {i: 2 if i in interrupted else 1 for i in ids}
        assert {j["replica"] for j in jobs} <= {replica_id(c), replica_id(d), *first}
