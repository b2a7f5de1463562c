"""Load benchmark of the HTTP service (a script, not a test).

Run: .venv/bin/python bench/bench_service.py [--clients 50]
Starts ``lowobs serve`` on 127.0.0.1 with 2 workers, sends ``--clients`` concurrent POSTs of fig7,
follows every job to its end, and prints POST latency (p50/p95), time to result (p50/p95), status
reads, throughput and errors: once polling every 0.2 s, once with long polls (``wait_s``), side by
side on fresh servers. Then a server with one worker and a queue of one is flooded, and the time
to a 429 is printed.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import httpx
import numpy as np

from planner.scenario import load_scenario

TOKEN = "bench-token-0123456789"


def _port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def serve(
    workers: int, queue: int, data_dir: str | None = None
) -> tuple[subprocess.Popen[str], str]:
    """Start the service (on a fresh data directory unless one is given) and wait until ready."""
    port = _port()
    env = {
        **os.environ, "LOWOBS_API_TOKEN": TOKEN,
        "LOWOBS_DATA_DIR": data_dir or tempfile.mkdtemp(),
        "LOWOBS_WORKERS": str(workers), "LOWOBS_QUEUE_SIZE": str(queue),
        "LOWOBS_LOG_LEVEL": "WARNING",
    }  # fmt: skip
    proc = subprocess.Popen(
        [sys.executable, "-m", "service.cli", "serve", "--port", str(port)],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    base = f"http://127.0.0.1:{port}"
    for _ in range(300):
        try:
            if httpx.get(f"{base}/readyz").status_code == 200:
                return proc, base
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    proc.kill()
    raise RuntimeError("service not ready")


def stop(proc: subprocess.Popen[str]) -> None:
    """Stop the service."""
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=30)


def load(clients: int, scenario: dict[str, Any], long_poll: bool) -> dict[str, float]:
    """POST ``clients`` plans at once to a fresh 2-worker service and follow each to its end.

    Polling: one thread reads every unfinished job every 0.2 s (what a simple client does).
    Long poll: each job is followed by its own ``GET ?wait_s=30``, answered when it ends.
    """
    headers = {"Authorization": f"Bearer {TOKEN}"}
    proc, base = serve(workers=2, queue=64)
    try:
        client = httpx.Client(
            base_url=base, timeout=60.0, headers=headers,
            limits=httpx.Limits(max_connections=clients + 4),
        )  # fmt: skip

        def post(_: int) -> tuple[float, int, str]:
            t0 = time.perf_counter()
            response = client.post("/v1/plans", json=scenario)
            body: dict[str, Any] = response.json()
            return time.perf_counter() - t0, response.status_code, str(body.get("id", ""))

        done: dict[str, float] = {}
        statuses: dict[str, str] = {}
        requests = 0
        started = time.perf_counter()
        with ThreadPoolExecutor(clients) as pool:
            posts = list(pool.map(post, range(clients)))
            ids = [job_id for _, code, job_id in posts if code == 202]

            def follow(job_id: str) -> tuple[str, str, float, int]:
                sent = 0
                while True:
                    sent += 1
                    body = client.get(
                        f"/v1/plans/{job_id}", params={"include_result": False, "wait_s": 30}
                    ).json()
                    if body["status"] in ("succeeded", "failed", "cancelled", "timed_out"):
                        return job_id, body["status"], time.perf_counter() - started, sent

            if long_poll:
                for job_id, status, at_s, sent in pool.map(follow, ids):
                    done[job_id], statuses[job_id] = at_s, status
                    requests += sent
        while not long_poll and len(done) < len(ids) and time.perf_counter() - started < 1800:
            for job_id in ids:
                if job_id in done:
                    continue
                body = client.get(f"/v1/plans/{job_id}", params={"include_result": False}).json()
                requests += 1
                if body["status"] in ("succeeded", "failed", "cancelled", "timed_out"):
                    done[job_id] = time.perf_counter() - started
                    statuses[job_id] = body["status"]
            time.sleep(0.2)
        wall = time.perf_counter() - started
    finally:
        stop(proc)
    latency = np.array([t for t, _, _ in posts])
    to_result = np.array(list(done.values()))
    errors = sum(code != 202 for _, code, _ in posts)
    errors += sum(status != "succeeded" for status in statuses.values())
    return {
        "post_p50_ms": float(np.percentile(latency, 50) * 1000),
        "post_p95_ms": float(np.percentile(latency, 95) * 1000),
        "result_p50_s": float(np.percentile(to_result, 50)),
        "result_p95_s": float(np.percentile(to_result, 95)),
        "completed": len(done), "errors": errors, "reads": requests,
        "plans_per_min": len(done) / wall * 60,
    }  # fmt: skip


def main() -> None:
    """Run both parts and print the figures."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--clients", type=int, default=50)
    args = parser.parse_args()
    scenario = load_scenario("fig7").model_dump(mode="json")
    headers = {"Authorization": f"Bearer {TOKEN}"}
    polled = load(args.clients, scenario, long_poll=False)
    waited = load(args.clients, scenario, long_poll=True)
    print(f"{args.clients} concurrent POSTs of fig7, 2 workers, side by side")
    print(f"  {'':18s} {'polling 0.2 s':>14s} {'long poll':>14s} {'ratio':>7s}")
    for key, label in (
        ("post_p50_ms", "POST p50 (ms)"), ("post_p95_ms", "POST p95 (ms)"),
        ("result_p50_s", "result p50 (s)"), ("result_p95_s", "result p95 (s)"),
        ("reads", "status reads"), ("completed", "completed"), ("errors", "errors"),
        ("plans_per_min", "plans/min"),
    ):  # fmt: skip
        a, b = polled[key], waited[key]
        ratio = f"{b / a:7.2f}" if a else "      -"
        print(f"  {label:18s} {a:14.1f} {b:14.1f} {ratio}")

    proc, base = serve(workers=1, queue=1)
    try:
        client = httpx.Client(base_url=base, timeout=60.0, headers=headers)
        codes, times = [], []
        for _ in range(4):
            t0 = time.perf_counter()
            response = client.post("/v1/plans", json=load_scenario("fig9").model_dump(mode="json"))
            times.append(time.perf_counter() - t0)
            codes.append((response.status_code, response.headers.get("Retry-After")))
    finally:
        stop(proc)
    print(f"full queue (1 worker, queue 1): answers {codes}, slowest {max(times) * 1000:.1f} ms")


if __name__ == "__main__":
    main()
