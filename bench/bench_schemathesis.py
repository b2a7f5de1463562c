"""Property-based attack on the HTTP API: schemathesis, every check, a fixed seed (a script).

Run: .venv/bin/python bench/bench_schemathesis.py [--max-examples 400] [--seed 1]
Starts ``lowobs serve`` on 127.0.0.1 (2 workers, a queue of 2, 5 s jobs, the allowlist holding
one address where nothing listens), runs ``st run`` over its OpenAPI with ``--checks all`` and
the examples, coverage and fuzzing phases, and prints from the HAR it records: requests sent,
answers by status class, server errors (the acceptance figure: 0), and each check's failures.
The stateful phase is left out: its chains queued planning jobs without an end in sight.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_service import TOKEN, serve


def main() -> None:
    """Run schemathesis against a fresh service and print the table."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--max-examples", type=int, default=400)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    os.environ.update(
        LOWOBS_UPLOAD_ALLOWLIST="udpout:127.0.0.1:9", LOWOBS_JOB_TIME_LIMIT_S="5",
        LOWOBS_UPLOAD_HEARTBEAT_TIMEOUT_S="1",
    )  # fmt: skip
    proc, base = serve(workers=2, queue=2)
    report = Path(tempfile.mkdtemp())
    started = time.monotonic()
    try:
        run = subprocess.run(
            [
                str(Path(sys.executable).with_name("st")), "run", f"{base}/openapi.json",
                "--checks", "all", "--max-examples", str(args.max_examples),
                "--seed", str(args.seed), "--phases", "examples,coverage,fuzzing",
                "--header", f"Authorization: Bearer {TOKEN}", "--request-timeout", "30",
                "--continue-on-failure", "--no-shrink",
                "--report", "har", "--report-har-path", str(report / "run.har"),
            ],
            capture_output=True, text=True, cwd=report,
        )  # fmt: skip
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    took_s = time.monotonic() - started
    entries = json.loads((report / "run.har").read_text())["log"]["entries"]
    codes = collections.Counter(int(e["response"]["status"]) for e in entries)
    classes = collections.Counter(f"{code // 100}xx" for code in codes.elements())
    server_errors = sum(n for code, n in codes.items() if code >= 500)
    print(f"schemathesis {args.max_examples} examples/operation, seed {args.seed}, "
          f"checks all, {took_s:.0f} s")  # fmt: skip
    print(f"{'requests':<28}{len(entries):>8}")
    for name, count in sorted(classes.items()):
        print(f"{'answers ' + name:<28}{count:>8}")
    print(f"{'server errors (5xx)':<28}{server_errors:>8}")
    for code, count in sorted(codes.items()):
        if code >= 500:
            print(f"{'  status ' + str(code):<28}{count:>8}")
    # The other checks' findings, as schemathesis sums them up at the end of its run.
    summary = run.stdout[run.stdout.rfind("SUMMARY") :] if "SUMMARY" in run.stdout else ""
    print(summary[-3000:] if summary else run.stdout[-3000:])


if __name__ == "__main__":
    main()
