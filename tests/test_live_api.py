"""Live missions over HTTP: a real uvicorn, the mock flying fig9 over UDP, a restart between.

The service uploads and starts the plan, follows the vehicle, takes a pop-up radar posted to
``/updates``, re-plans and splices it (seen in the state and on the event stream), is stopped
with SIGTERM while the vehicle flies and started again on the same data directory: it reads the
vehicle's mission back, finds it is the one in force, and follows on with nothing recorded lost
and nothing sent again. Killed with SIGKILL, the next process does the same from what was
written. DELETE then leaves the vehicle flying.
"""

from __future__ import annotations

import json
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx

from planner.handover import point_beside
from planner.mission import MissionPlan
from service.store import SQLiteStore
from sitl_mock.vehicle import MockVehicle, VehicleConfig
from tests.conftest import free_udp_port, served

TIME_SCALE = 40.0
#: As in test_live_splice: the handover 400 mission seconds on, after T1.
LEAD_FLOOR_S = 400.0
POPUP_AT_S = 500.0


def _seed_plan(data_dir: Path, plan: MissionPlan) -> str:
    """Store fig9's plan as a succeeded job (the planning itself is test_service's)."""
    store = SQLiteStore(data_dir / "lowobs.sqlite3")
    try:
        job = store.create_job(plan.scenario.model_dump(mode="json"))
        store.update_job(
            job.id, status="succeeded", finished_at=time.time(),
            result=plan.to_document().model_dump(mode="json"),
        )  # fmt: skip
    finally:
        store.close()
    return job.id


def _events(stream: httpx.Response) -> Iterator[tuple[str, dict[str, Any]]]:
    """Parse a text/event-stream into (event, data) pairs."""
    kind, data = "message", ""
    for line in stream.iter_lines():
        if line.startswith("event:"):
            kind = line.partition(":")[2].strip()
        elif line.startswith("data:"):
            data += line.partition(":")[2].strip()
        elif not line and data:
            yield kind, json.loads(data)
            kind, data = "message", ""


def _wait(client: httpx.Client, path: str, ok: Any, timeout_s: float, what: str) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        body: dict[str, Any] = client.get(path).json()
        if ok(body):
            return body
        assert time.monotonic() < deadline, f"{what} not within {timeout_s} s: {body}"
        time.sleep(0.1)


def _accepted_uploads(vehicle: MockVehicle) -> int:
    return sum("accepted" in e for e in vehicle.events)


def test_a_live_mission_replans_a_popup_and_survives_a_service_restart(
    tmp_path: Path, fig9_plan: MissionPlan
) -> None:
    job_id = _seed_plan(tmp_path, fig9_plan)
    north, east = point_beside(fig9_plan.to_document(), 1150.0, -12.0)
    port = free_udp_port()
    connection = f"udpout:127.0.0.1:{port}"
    config = VehicleConfig(autopilot="ardupilot", time_scale=TIME_SCALE)
    with MockVehicle(f"udpin:127.0.0.1:{port}", config) as vehicle:
        with served(tmp_path, allowlist=connection) as client:
            refused = client.post(
                "/v1/missions", json={"plan_id": job_id, "connection": "udpout:127.0.0.1:9"}
            )
            assert refused.status_code == 403, refused.text
            created = client.post(
                "/v1/missions",
                json={"plan_id": job_id, "connection": connection, "lead_floor_s": LEAD_FLOOR_S},
            )
            assert created.status_code == 202, created.text
            mission_id = created.json()["id"]
            path = f"/v1/missions/{mission_id}"
            assert created.headers["Location"] == path
            again = client.post("/v1/missions", json={"plan_id": job_id, "connection": connection})
            assert again.status_code == 409 and mission_id in again.text

            # Bad updates: 422 naming the field, nothing recorded.
            for bad_update, field in (
                ({"remove_radars": ["R9"]}, "remove_radars"),
                ({"add_radars": [{"name": "R4", "north_km": "far"}]}, "north_km"),
                ({"add_radars": [], "bogus": 1}, "bogus"),
            ):
                bad = client.post(f"{path}/updates", json=bad_update)
                assert bad.status_code == 422 and field in bad.text, (bad_update, bad.text)

            flying = _wait(
                client, path,
                lambda b: (b["state"].get("plan_time_s") or 0.0) >= POPUP_AT_S, 60,
                "the vehicle at the pop-up time",
            )  # fmt: skip
            assert flying["status"] == "flying" and flying["updates"] == []
            # W1 was passed at 352 s: it cannot move any more (nothing recorded either).
            passed = client.post(
                f"{path}/updates",
                json={"move_waypoints": [{"name": "W1", "north_km": 0.0, "east_km": 0.0}]},
            )
            assert passed.status_code == 422 and "route point ahead" in passed.text, passed.text
            posted = client.post(
                f"{path}/updates",
                json={"add_radars": [{"name": "R4", "north_km": north, "east_km": east}]},
            )
            assert posted.status_code == 202, posted.text
            update_id = posted.json()["id"]

            # The event stream: telemetry, the update, its re-plan.
            kinds: list[str] = []
            with client.stream("GET", f"{path}/events", timeout=60.0) as stream:
                assert stream.headers["content-type"].startswith("text/event-stream")
                for kind, data in _events(stream):
                    kinds.append(kind)
                    if kind == "replan":
                        replan = data
                        break
            # (The stream starts with what was kept: the rehearsal at the start is among it.)
            assert {"state", "update", "status", "rehearsal"} <= set(kinds), kinds
            assert replan["update_id"] == update_id and replan["outcome"] == "spliced", replan

            body = _wait(client, path, lambda b: b["updates"][0]["record"], 30, "the record")
            [update] = body["updates"]
            assert update["id"] == update_id and update["status"] == "spliced"
            timings = update["record"]["timings_s"]
            steps = ["queued", "predict", "solve", "convert", "upload", "verify"]
            assert list(timings)[:6] == steps, timings
            assert body["items_in_force"] == len(vehicle.mission)
            state = body["state"]
            assert state["vehicle"]["mode"] == "AUTO" and state["link"]["positions"] > 100
            with_plan = client.get(path, params={"include_plan": True}).json()
            assert any(r["name"] == "R4" for r in with_plan["plan"]["scenario"]["radars"])
            uploads = _accepted_uploads(vehicle)
            positions = state["link"]["positions"]

        # SIGTERM: the service stops following but leaves the mission to the next process.
        with served(tmp_path, allowlist=connection) as client:
            body = _wait(
                client, path,
                lambda b: b["status"] == "flying" and b["state"]["link"]["positions"] > positions
                and b["state"]["plan_time_s"] > 1000.0 and b["state"]["flown"] is not None,
                60, "the mission followed again",
            )  # fmt: skip
            # The flown track, scored on the tables, runs on across the restart: from the start,
            # on the vehicle's clock, through the gap the service was down (the vehicle flew
            # about 400 s of it unheard; the score joins the positions on either side).
            flown = body["state"]["flown"]
            time_now = body["state"]["plan_time_s"]
            [gap] = body["state"]["link"]["gaps_s"]  # the restart, said as such
            assert gap[0] < gap[1] and gap[1] - gap[0] > 40.0, gap
            # (Re-scored every 5 wall seconds: 200 mission seconds at 40x.)
            assert 0.0 <= time_now - flown["mission_time_s"] < 250.0, (flown, time_now)
            assert body["updates"] == [update]  # nothing recorded lost
            assert _accepted_uploads(vehicle) == uploads  # read back, nothing sent again
            assert body["items_in_force"] == len(vehicle.mission)
            positions = body["state"]["link"]["positions"]
            time.sleep(2.5)  # a flush of the flown track (every 2 s) since that count
            # SIGKILL: no shutdown at all. The next process has what was written, at most the
            # last 2 s of telemetry short.
            os.kill(int(client.headers["X-Test-Pid"]), signal.SIGKILL)
            killed_at_s = time.monotonic()

        with served(tmp_path, allowlist=connection) as client:
            body = _wait(
                client, path,
                lambda b: b["status"] == "flying" and len(b["state"]["link"]["gaps_s"]) == 2,
                60, "the mission followed after a SIGKILL",
            )  # fmt: skip
            print(f"SIGKILL to flying again: {time.monotonic() - killed_at_s:.1f} s")
            state = body["state"]
            assert state["link"]["positions"] > positions, (state["link"], positions)
            first, second = state["link"]["gaps_s"]
            assert first == gap and second[0] > gap[1] and second[1] > second[0], (gap, second)
            assert body["updates"] == [update]
            assert _accepted_uploads(vehicle) == uploads
            assert body["items_in_force"] == len(vehicle.mission)
            stopped = client.delete(path)
            assert stopped.status_code == 200 and stopped.json()["status"] == "stopped"
            assert client.get(path).json()["status"] == "stopped"
            gone = client.post(f"{path}/updates", json={"remove_radars": ["R4"]})
            assert gone.status_code == 409, gone.text
            seq = vehicle.current
            time.sleep(2.0)  # 80 mission seconds
            assert vehicle.current > seq or vehicle.finished  # still flying its mission
