"""Load benchmark of the HTTP service (a script, not a test).

Run: .venv/bin/python bench/bench_service.py [--clients 50]
Starts ``lowobs serve`` on 127.0.0.1 with 2 workers, sends ``--clients`` concurrent POSTs of fig7,
polls every job to its end, and prints POST latency (p50/p95), time to result (p50/p95),
throughput and errors. Then a server with one worker and a queue of one is flooded, and the time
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


def main() -> None:
    """Run both parts and print the figures."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--clients", type=int, default=50)
    args = parser.parse_args()
    scenario = load_scenario("fig7").model_dump(mode="json")
    headers = {"Authorization": f"Bearer {TOKEN}"}

    proc, base = serve(workers=2, queue=64)
    try:
        client = httpx.Client(base_url=base, timeout=60.0, headers=headers)

        def post(_: int) -> tuple[float, int, str]:
            t0 = time.perf_counter()
            response = client.post("/v1/plans", json=scenario)
            body: dict[str, Any] = response.json()
            return time.perf_counter() - t0, response.status_code, str(body.get("id", ""))

        started = time.perf_counter()
        with ThreadPoolExecutor(args.clients) as pool:
            posts = list(pool.map(post, range(args.clients)))
        ids = [job_id for _, code, job_id in posts if code == 202]
        done: dict[str, float] = {}
        statuses: dict[str, str] = {}
        while len(done) < len(ids) and time.perf_counter() - started < 1800:
            for job_id in ids:
                if job_id in done:
                    continue
                body = client.get(f"/v1/plans/{job_id}", params={"include_result": False}).json()
                if body["status"] in ("succeeded", "failed", "cancelled"):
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
    p50, p95 = (np.percentile(latency, q) * 1000 for q in (50, 95))
    r50, r95 = (np.percentile(to_result, q) for q in (50, 95))
    print(f"{args.clients} concurrent POSTs of fig7, 2 workers")
    print(f"  POST latency     p50 {p50:7.1f} ms   p95 {p95:7.1f} ms")
    print(f"  time to result   p50 {r50:7.1f} s    p95 {r95:7.1f} s")
    rate = len(done) / wall * 60
    print(f"  completed {len(done)}/{args.clients}, errors {errors}, {rate:.1f} plans/min")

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
