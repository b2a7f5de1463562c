"""The HTTP service, end to end: a real uvicorn on 127.0.0.1, a real mock vehicle over UDP."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from planner.scenario import load_scenario
from sitl_mock.vehicle import MockVehicle, VehicleConfig
from tests.conftest import AUTH, NO_AUTH, TOKEN, free_udp_port, poll_status, served


def test_plan_upload_fly_and_history_survive_a_restart(tmp_path: Path) -> None:
    vehicle_port = free_udp_port()
    connection = f"udpout:127.0.0.1:{vehicle_port}"
    scenario = load_scenario("fig9").model_dump(mode="json")
    with MockVehicle(f"udpin:127.0.0.1:{vehicle_port}", VehicleConfig(time_scale=1000)) as vehicle:
        with served(tmp_path, allowlist=connection) as client:
            created = client.post("/v1/plans", json=scenario, headers=AUTH)
            assert created.status_code == 202
            job_id = created.json()["id"]
            assert created.headers["Location"] == f"/v1/plans/{job_id}"
            job = poll_status(client, f"/v1/plans/{job_id}", {"succeeded", "failed"}, 120)
            assert job["status"] == "succeeded", job
            assert job["progress"]["legs_done"] == job["progress"]["legs"] == 7  # 6 + to loiter
            metrics = job["result"]["metrics"]
            assert (
                metrics["expected_detections"]
                < job["result"]["straight_line_metrics"]["expected_detections"]
            )
            mission = client.get(f"/v1/plans/{job_id}/mission", params={"profile": "px4"}).json()
            assert mission["items"] and mission["max_deviation_m"] <= 100.0 + 1e-6
            for fmt, marker in (("wpl", b"QGC WPL 110"), ("geojson", b"FeatureCollection"),
                                ("plan", b'"fileType"'), ("png", b"\x89PNG")):  # fmt: skip
                exported = client.get(f"/v1/plans/{job_id}/export", params={"format": fmt})
                assert exported.status_code == 200 and marker in exported.content[:200]
            started = client.post(
                f"/v1/plans/{job_id}/uploads", headers=AUTH,
                json={"connection": connection, "profile": "ardupilot", "verify": True,
                      "start": True},
            )  # fmt: skip
            assert started.status_code == 202
            upload_id = started.json()["id"]
            upload = poll_status(
                client, f"/v1/plans/{job_id}/uploads/{upload_id}", {"succeeded", "failed"}, 60
            )
            assert upload["status"] == "succeeded", upload
            assert upload["outcome"]["verified"] and upload["outcome"]["started"]
            assert vehicle.wait_finished(60.0)
        # A new process on the same data directory reads the history back from SQLite.
        with served(tmp_path, allowlist=connection) as client:
            job = client.get(f"/v1/plans/{job_id}").json()
            assert job["status"] == "succeeded" and job["result"]["legs"]
            history = client.get(f"/v1/plans/{job_id}/uploads").json()
            assert [u["id"] for u in history] == [upload_id]
            assert history[0]["request"]["connection"] == connection
            assert history[0]["status"] == "succeeded" and history[0]["finished_at"] is not None


def test_a_job_survives_the_server_being_killed(tmp_path: Path) -> None:
    scenario = load_scenario("fig9").model_dump(mode="json")
    with served(tmp_path) as client:
        job_id = client.post("/v1/plans", json=scenario, headers=AUTH).json()["id"]
        poll_status(client, f"/v1/plans/{job_id}", {"running"}, 30)
        os.kill(int(client.headers["X-Test-Pid"]), signal.SIGKILL)
        time.sleep(0.5)
    with served(tmp_path) as client:
        job = poll_status(client, f"/v1/plans/{job_id}", {"succeeded", "failed"}, 120)
        assert job["status"] == "succeeded"
        assert job["attempts"] == 2  # the interrupted run and the one after the restart


def test_auth_allowlist_and_bad_input(tmp_path: Path) -> None:
    scenario = load_scenario("fig7").model_dump(mode="json")
    with served(tmp_path, allowlist="udpout:127.0.0.1:9") as client:
        assert client.post("/v1/plans", json=scenario, headers=NO_AUTH).status_code == 401
        assert client.get("/v1/scenarios", headers=NO_AUTH).status_code == 401  # reads too
        wrong = {"Authorization": "Bearer nope"}
        assert client.post("/v1/plans", json=scenario, headers=wrong).status_code == 401
        assert client.delete("/v1/plans/x", headers=NO_AUTH).status_code == 401
        assert (
            client.post(
                "/v1/plans/x/uploads", json={"connection": "udpout:1.2.3.4:5"}, headers=NO_AUTH
            ).status_code
            == 401
        )
        bad = client.post("/v1/plans", json={**scenario, "vehicle": {**scenario["vehicle"],
                          "speed_min_km_s": -1}}, headers=AUTH)  # fmt: skip
        assert bad.status_code == 422
        assert any("speed_min_km_s" in str(e["loc"]) for e in bad.json()["detail"])
        unknown = client.post("/v1/plans", json={**scenario, "colour": "red"}, headers=AUTH)
        assert unknown.status_code == 422 and "colour" in unknown.text
        big = client.post(
            "/v1/plans", content=b"{" + b" " * 2_000_000 + b"}", headers={**AUTH,
            "Content-Type": "application/json"},
        )  # fmt: skip
        assert big.status_code == 413
        job_id = client.post("/v1/plans", json=scenario, headers=AUTH).json()["id"]
        poll_status(client, f"/v1/plans/{job_id}", {"succeeded"}, 60)
        # Off the allowlist: 403, and no socket: nothing listens on that port to notice, so the
        # upload history must stay empty (no upload job was even created).
        listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        listener.bind(("127.0.0.1", 0))
        listener.settimeout(1.0)
        off_list = f"udpout:127.0.0.1:{listener.getsockname()[1]}"
        denied = client.post(
            f"/v1/plans/{job_id}/uploads", json={"connection": off_list}, headers=AUTH
        )
        assert denied.status_code == 403 and "LOWOBS_UPLOAD_ALLOWLIST" in denied.text
        with pytest.raises(TimeoutError):
            listener.recv(100)
        listener.close()
        assert client.get(f"/v1/plans/{job_id}/uploads").json() == []
        assert client.get("/v1/scenarios").json() == ["fig7", "fig8", "fig9", "sitl"]
        assert client.get("/v1/scenarios/nope").status_code == 404
        assert "lowobs_http_requests_total" in client.get("/metrics").text
        traced = client.get("/v1/scenarios", headers={"X-Request-ID": "trace-me-42"})
        assert traced.headers["X-Request-ID"] == "trace-me-42"
        logged = [json.loads(line) for line in (tmp_path.glob("serve-*.log").__next__()
                  .read_text().splitlines()) if line.startswith("{")]  # fmt: skip
        assert any(entry.get("request_id") == "trace-me-42" for entry in logged)
        assert any(entry.get("job_id") == job_id for entry in logged)


def test_cancel_and_full_queue(tmp_path: Path) -> None:
    scenario = load_scenario("fig9").model_dump(mode="json")
    with served(tmp_path, LOWOBS_WORKERS="1", LOWOBS_QUEUE_SIZE="1") as client:
        first = client.post("/v1/plans", json=scenario, headers=AUTH).json()["id"]
        second = client.post("/v1/plans", json=scenario, headers=AUTH).json()["id"]
        started = time.monotonic()
        full = client.post("/v1/plans", json=scenario, headers=AUTH)
        assert full.status_code == 429 and int(full.headers["Retry-After"]) >= 1
        assert time.monotonic() - started < 2.0
        assert client.delete(f"/v1/plans/{second}", headers=AUTH).status_code == 200
        assert client.get(f"/v1/plans/{second}").json()["status"] == "cancelled"
        poll_status(client, f"/v1/plans/{first}", {"running"}, 30)
        client.delete(f"/v1/plans/{first}", headers=AUTH)
        job = poll_status(client, f"/v1/plans/{first}", {"cancelled", "failed", "succeeded"}, 40)
        assert job["status"] == "cancelled"


def test_schemathesis_finds_no_server_error(tmp_path: Path) -> None:
    """Property-based requests from the OpenAPI spec (bounded, seeded): never a 5xx.

    The stateful phase (chains of calls along links) is left out: it queued planning jobs for
    10 minutes without an end in sight; the three phases run here send about a thousand requests.
    It found a real 500 when first run: squares of 1e297 km coordinates overflowing in validation,
    now bounded fields. The vehicle verbs answer 504 by design when the vehicle on the allowlist
    (here a discard port) is silent, and 502 when one refuses: those two are allowed there, and
    only there (schemathesis learns the allowlisted connection from ``/v1/vehicle/connections``).
    """
    schemathesis = Path(sys.executable).with_name("st")
    vehicle_verbs = [
        "GET /v1/vehicle/mission", "DELETE /v1/vehicle/mission",
        "PUT /v1/vehicle/mission/current", "GET /v1/vehicle/state",
    ]  # fmt: skip
    (tmp_path / "schemathesis.toml").write_text(
        "".join(
            f'[[operations]]\ninclude-name = "{verb}"\n'
            'checks.not_a_server_error.expected-statuses = ["2xx", "3xx", "4xx", "502", "504"]\n'
            for verb in vehicle_verbs
        )
    )
    with served(
        tmp_path, allowlist="udpout:127.0.0.1:9", LOWOBS_JOB_TIME_LIMIT_S="5",
        LOWOBS_QUEUE_SIZE="2",
        # Each request to the silent vehicle waits this long for its heartbeat (10 s default).
        LOWOBS_UPLOAD_HEARTBEAT_TIMEOUT_S="0.5",
    ) as client:  # fmt: skip
        run = subprocess.run(
            [
                str(schemathesis), "run", f"{client.base_url}/openapi.json",
                "--checks", "not_a_server_error", "--max-examples", "30", "--seed", "1",
                "--phases", "examples,coverage,fuzzing",
                "--header", f"Authorization: Bearer {TOKEN}", "--request-timeout", "30",
            ],
            capture_output=True, text=True, timeout=600, cwd=tmp_path,
        )  # fmt: skip
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]


def test_the_demo_vehicle_lets_a_new_user_plan_and_upload_at_once(tmp_path: Path) -> None:
    """README command (a): `lowobs serve --demo-vehicle`, then the banner's commands work."""
    demo_port = free_udp_port()
    with served(tmp_path, args=("--demo-vehicle", str(demo_port))) as client:
        banner = next(tmp_path.glob("serve-*.log")).read_text()
        connection = f"udpout:127.0.0.1:{demo_port}"
        assert f'\\"connection\\": \\"{connection}\\"' not in banner  # shell-ready quoting
        assert f'"connection": "{connection}"' in banner and "/uploads" in banner
        job = client.post("/v1/plans", json=load_scenario("fig8").model_dump(), headers=AUTH)
        assert job.status_code == 202
        done = poll_status(client, job.headers["location"], {"succeeded", "failed"}, 120)
        assert done["status"] == "succeeded"
        upload = client.post(
            f"{job.headers['location']}/uploads", json={"connection": connection, "start": True},
            headers=AUTH,
        )  # fmt: skip
        assert upload.status_code == 202, upload.text
        result = poll_status(
            client, f"{job.headers['location']}/uploads/{upload.json()['id']}",
            {"succeeded", "failed"}, 60,
        )  # fmt: skip
        assert result["status"] == "succeeded", result
        assert result["outcome"]["verified"] and result["outcome"]["started"]


def test_a_client_that_trickles_its_body_is_cut_off(tmp_path: Path) -> None:
    """Issue 12, 14: no read timeout held a request open for as long as its client trickled."""
    with served(tmp_path, LOWOBS_REQUEST_BODY_TIMEOUT_S="2") as client:
        port = int(str(client.base_url).rsplit(":", 1)[1].strip("/"))
        with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
            sock.sendall(
                b"POST /v1/plans HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                + f"Authorization: Bearer {TOKEN}\r\n".encode()
                + b"Content-Length: 1000\r\n\r\n{"
            )
            started = time.monotonic()
            answer = b""
            sock.settimeout(0.5)
            while time.monotonic() - started < 8 and b"\r\n\r\n" not in answer:
                try:
                    sock.sendall(b" ")  # one byte every half second
                    answer += sock.recv(4096)
                except TimeoutError:
                    continue
                except OSError:
                    break
            took_s = time.monotonic() - started
        assert answer.startswith(b"HTTP/1.1 408"), answer[:200]
        assert 1.5 < took_s < 6.0, took_s
