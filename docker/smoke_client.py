"""Smoke client for docker/smoke.sh: plan fig7 through the API, upload it to the mock, check.

Standard library only (it runs on the host, outside any virtual environment).
Usage: python3 smoke_client.py BASE_URL TOKEN CONNECTION
"""

from __future__ import annotations

import json
import sys
import time
import urllib.request
from typing import Any


def call(method: str, url: str, token: str | None = None, body: Any = None) -> tuple[int, Any]:
    """One JSON request; returns (status, decoded body)."""
    data = json.dumps(body).encode() if body is not None else None
    request = urllib.request.Request(url, data=data, method=method)
    request.add_header("Content-Type", "application/json")
    if token:
        request.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return response.status, json.loads(response.read() or b"null")
    except urllib.error.HTTPError as error:
        return error.code, json.loads(error.read() or b"null")


def poll(url: str, token: str, done: set[str], timeout_s: float) -> dict[str, Any]:
    """GET ``url`` until its status is in ``done``."""
    deadline = time.monotonic() + timeout_s
    while True:
        _, body = call("GET", url, token)
        if body["status"] in done or time.monotonic() > deadline:
            return body
        time.sleep(0.5)


def main() -> int:
    """Run the smoke sequence; exit 0 when every step passed."""
    base, token, connection = sys.argv[1:4]
    assert call("GET", f"{base}/v1/scenarios/fig7")[0] == 401  # reads need a token too
    status, scenario = call("GET", f"{base}/v1/scenarios/fig7", token)
    assert status == 200, status
    assert call("POST", f"{base}/v1/plans", None, scenario)[0] == 401
    status, created = call("POST", f"{base}/v1/plans", token, scenario)
    assert status == 202, (status, created)
    job = poll(f"{base}/v1/plans/{created['id']}", token, {"succeeded", "failed"}, 300)
    assert job["status"] == "succeeded", job
    status, upload = call(
        "POST", f"{base}/v1/plans/{created['id']}/uploads", token,
        {"connection": connection, "verify": True, "start": True},
    )  # fmt: skip
    assert status == 202, (status, upload)
    result = poll(
        f"{base}/v1/plans/{created['id']}/uploads/{upload['id']}",
        token,
        {"succeeded", "failed"},
        120,
    )
    assert result["status"] == "succeeded", result
    metrics = job["result"]["metrics"]
    print(
        f"smoke: planned fig7 (P(detect) {metrics['detection_probability']:.3g}), uploaded "
        f"{result['outcome']['items']} items, verified and started"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
