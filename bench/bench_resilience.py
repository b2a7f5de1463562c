"""Resilience benchmark of the HTTP service: bursts, kill -9 of the server, kill -9 of a worker.

Run: .venv/bin/python bench/bench_resilience.py [--burst 200] [--kills 2]
(a script, not a test: it starts ``lowobs serve`` on 127.0.0.1 several times and takes ~2 min).

1. Burst: ``--burst`` simultaneous POSTs of fig7 against 1 worker and a queue of 4. Every answer
   must be 202 or 429 (with Retry-After); recovery is the time from the last answer of the burst
   until ``/readyz`` answers 200 and a GET answers within 3x its idle latency, and, separately,
   until a new POST is admitted again (that one waits for the queue to drain).
2. kill -9 of the server, ``--kills`` times on one data directory: jobs are admitted, the server
   is killed while some run, restarted, and every admitted id must be found again and end
   ``succeeded``.
3. kill -9 of a planning worker: the job it ran is queued again (its second attempt) and must
   end ``succeeded`` on the replacement, the jobs queued behind it must all succeed, and the time
   to the replacement's first result is shown.
"""

from __future__ import annotations

import argparse
import os
import signal
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from bench_service import TOKEN, serve, stop

from planner.scenario import load_scenario

HEADERS = {"Authorization": f"Bearer {TOKEN}"}
ENDED = ("succeeded", "failed", "cancelled", "timed_out")


def _workers(pid: int) -> list[int]:
    """The planning workers among the children of ``pid``, from /proc (Linux).

    A spawn context also starts multiprocessing's resource tracker; that one is left alone.
    """
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        for child in (task / "children").read_text().split():
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
            if b"spawn_main" in cmdline and b"resource_tracker" not in cmdline:
                found.append(int(child))
    return found


def _wait_ended(
    client: httpx.Client, ids: list[str], timeout_s: float
) -> dict[str, dict[str, Any]]:
    """Poll every job until it ends (or the timeout); the last body of each."""
    last: dict[str, dict[str, Any]] = {}
    deadline = time.perf_counter() + timeout_s
    while time.perf_counter() < deadline:
        for job_id in ids:
            if job_id in last and last[job_id].get("status") in ENDED:
                continue
            response = client.get(f"/v1/plans/{job_id}", params={"include_result": False})
            last[job_id] = response.json() if response.status_code == 200 else {"status": "404"}
        if all(body.get("status") in ENDED for body in last.values()) and len(last) == len(ids):
            break
        time.sleep(0.2)
    return last


def burst(n_requests: int) -> None:
    """Part 1: a burst against a small queue, and how fast the service answers normally again."""
    scenario = load_scenario("fig7").model_dump(mode="json")
    proc, base = serve(workers=1, queue=4)
    try:
        client = httpx.Client(base_url=base, timeout=60.0, headers=HEADERS)
        idle = [
            (time.perf_counter(), client.get("/v1/scenarios"), time.perf_counter())
            for _ in range(20)
        ]
        idle_s = float(np.median([t1 - t0 for t0, _, t1 in idle]))

        def post(_: int) -> tuple[int, str | None, float]:
            with httpx.Client(base_url=base, timeout=60.0, headers=HEADERS) as own:
                response = own.post("/v1/plans", json=scenario)
            return response.status_code, response.headers.get("Retry-After"), time.perf_counter()

        with ThreadPoolExecutor(n_requests) as pool:
            answers = list(pool.map(post, range(n_requests)))
        burst_end = max(t for _, _, t in answers)
        normal_at = admitted_at = None
        while admitted_at is None and time.perf_counter() - burst_end < 300:
            if normal_at is None:
                t0 = time.perf_counter()
                ready = client.get("/readyz").status_code == 200
                listed = client.get("/v1/scenarios").status_code == 200
                if ready and listed and time.perf_counter() - t0 <= 3 * 2 * idle_s + 0.01:
                    normal_at = time.perf_counter()
            response = client.post("/v1/plans", json=scenario)
            if response.status_code == 202:
                admitted_at = time.perf_counter()
            else:
                time.sleep(0.05)
    finally:
        stop(proc)
    codes: dict[int, int] = {}
    for code, _, _ in answers:
        codes[code] = codes.get(code, 0) + 1
    shed_without_retry = sum(code == 429 and not retry for code, retry, _ in answers)
    print(f"1. burst of {n_requests} POSTs, 1 worker, queue 4 (idle GET {idle_s * 1000:.1f} ms)")
    print(f"   answers {dict(sorted(codes.items()))}, 429 without Retry-After {shed_without_retry}")
    normal = "never" if normal_at is None else f"{normal_at - burst_end:.2f} s"
    admitted = "never" if admitted_at is None else f"{admitted_at - burst_end:.2f} s"
    print(f"   answering normally after {normal}; next POST admitted after {admitted}")


def server_kills(kills: int) -> None:
    """Part 2: kill -9 of the server while jobs run; every admitted job must survive."""
    scenario = load_scenario("fig7").model_dump(mode="json")
    data_dir = tempfile.mkdtemp()
    admitted: list[str] = []
    for round_no in range(kills):
        proc, base = serve(workers=2, queue=64, data_dir=data_dir)
        client = httpx.Client(base_url=base, timeout=60.0, headers=HEADERS)
        for _ in range(8):
            response = client.post("/v1/plans", json=scenario)
            assert response.status_code == 202, response.text
            admitted.append(response.json()["id"])
        while not any(
            client.get(f"/v1/plans/{j}", params={"include_result": False}).json()["status"]
            == "running"
            for j in admitted[-8:]
        ):
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        print(f"2. kill -9 #{round_no + 1}: server killed with {len(admitted)} jobs admitted")
    proc, base = serve(workers=2, queue=64, data_dir=data_dir)
    try:
        client = httpx.Client(base_url=base, timeout=60.0, headers=HEADERS)
        t0 = time.perf_counter()
        last = _wait_ended(client, admitted, 600)
        wall = time.perf_counter() - t0
    finally:
        stop(proc)
    lost = sum(body.get("status") == "404" for body in last.values())
    succeeded = sum(body.get("status") == "succeeded" for body in last.values())
    rerun = sum(int(body.get("attempts", 0)) > 1 for body in last.values())
    print(f"   after restart: {len(admitted)} admitted, {lost} lost, {succeeded} succeeded")
    print(f"   ({rerun} re-run after an interrupted attempt), all ended in {wall:.1f} s")


def worker_kill() -> None:
    """Part 3: kill -9 of the worker that runs a job; the pool replaces it and goes on."""
    slow = load_scenario("fig9").model_dump(mode="json")
    fast = load_scenario("fig7").model_dump(mode="json")
    proc, base = serve(workers=1, queue=16)
    try:
        client = httpx.Client(base_url=base, timeout=60.0, headers=HEADERS)
        victim = client.post("/v1/plans", json=slow).json()["id"]
        behind = [client.post("/v1/plans", json=fast).json()["id"] for _ in range(4)]
        while client.get(f"/v1/plans/{victim}").json()["status"] != "running":
            time.sleep(0.05)
        workers = _workers(proc.pid)
        killed_at = time.perf_counter()
        for pid in workers:
            os.kill(pid, signal.SIGKILL)
        victim_end = _wait_ended(client, [victim], 120)[victim]
        reported_s = time.perf_counter() - killed_at
        first_done = None
        last: dict[str, dict[str, Any]] = {}
        while time.perf_counter() - killed_at < 300:
            last = {j: client.get(f"/v1/plans/{j}").json() for j in behind}
            if first_done is None and any(b["status"] == "succeeded" for b in last.values()):
                first_done = time.perf_counter() - killed_at
            if all(b["status"] in ENDED for b in last.values()):
                break
            time.sleep(0.1)
        ready = client.get("/readyz").status_code
    finally:
        stop(proc)
    ok = sum(b["status"] == "succeeded" for b in last.values())
    print(f"3. kill -9 of the worker process {workers} running fig9")
    print(f"   killed job: {victim_end['status']} at attempt {victim_end['attempts']} "
          f"({victim_end.get('error')!r}) after {reported_s:.2f} s")  # fmt: skip
    first = "never" if first_done is None else f"{first_done:.2f} s"
    print(f"   queued behind it: {ok}/{len(behind)} succeeded, first after {first}; "
          f"/readyz {ready}")  # fmt: skip


def main() -> None:
    """Run the three parts and print their figures."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--burst", type=int, default=200)
    parser.add_argument("--kills", type=int, default=2)
    args = parser.parse_args()
    burst(args.burst)
    server_kills(args.kills)
    worker_kill()


if __name__ == "__main__":
    main()
