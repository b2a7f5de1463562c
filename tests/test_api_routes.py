"""The API in process: the app served over httpx's ASGI transport, its lifespan run, a real pool.

Fast checks of each router (the real-uvicorn tests in test_service.py stay for the process-level
behaviour: restarts, signals, the access log).
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from tempfile import NamedTemporaryFile
from typing import Any

import pytest
from pydantic import SecretStr
from pymavlink import mavwp

from planner.scenario import load_scenario
from service.api.app import create_app
from service.job_watch import JobWatch
from service.settings import Settings
from sitl_mock.vehicle import MockVehicle, VehicleConfig
from tests.conftest import NO_AUTH, InProcessClient, free_udp_port

TOKEN = "in-process-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def vehicle() -> Iterator[MockVehicle]:
    """A mock ArduPilot vehicle on the API's allowlist (``vehicle.connection_string``)."""
    port = free_udp_port()
    with MockVehicle(f"udpin:127.0.0.1:{port}", VehicleConfig(time_scale=20.0)) as mock:
        yield mock


def _connection(vehicle: MockVehicle) -> str:
    return vehicle.link.connection.replace("udpin:", "udpout:")


@pytest.fixture(scope="module")
def api(
    tmp_path_factory: pytest.TempPathFactory, vehicle: MockVehicle
) -> Iterator[InProcessClient]:
    data = Path(tmp_path_factory.mktemp("api"))
    settings = Settings(
        api_token=SecretStr(TOKEN), data_dir=data, workers=1, queue_size=4,
        upload_allowlist=["udpout:127.0.0.1:9", _connection(vehicle)], max_request_bytes=200_000,
        upload_heartbeat_timeout_s=1.0,
    )  # fmt: skip
    with InProcessClient(create_app(settings), headers=AUTH) as client:
        yield client


@pytest.fixture(scope="module")
def fig8_job(api: InProcessClient) -> dict[str, Any]:
    scenario = load_scenario("fig8").model_dump(mode="json")
    created = api.request("POST", "/v1/plans", json=scenario, headers=AUTH)
    assert created.status_code == 202, created.text
    assert created.headers["location"] == f"/v1/plans/{created.json()['id']}"
    deadline = time.monotonic() + 120
    while True:
        job: dict[str, Any] = api.request("GET", created.headers["location"]).json()
        if job["status"] in ("succeeded", "failed") or time.monotonic() > deadline:
            return job
        time.sleep(0.1)


def test_a_plan_is_queued_planned_and_read_back(fig8_job: dict[str, Any]) -> None:
    assert fig8_job["status"] == "succeeded", fig8_job["error"]
    # fig8's leg, and the way from its target to a loiter clear of the zones.
    assert fig8_job["progress"]["legs_done"] == fig8_job["progress"]["legs"] == 2
    result = fig8_job["result"]
    assert result["succeeded"] and result["legs"][0]["trajectory"]["order"] == 5
    assert result["metrics"]["detection_probability"] < 1e-3


def test_missions_and_exports_of_a_succeeded_plan(
    api: InProcessClient, fig8_job: dict[str, Any]
) -> None:
    mission = api.request("GET", f"/v1/plans/{fig8_job['id']}/mission?profile=px4")
    assert mission.status_code == 200
    body = mission.json()
    assert body["profile"] == "px4" and body["max_deviation_m"] <= 100.0 + 1e-6
    # The first waypoint, then the DO_CHANGE_SPEED of the segment from it (run on reaching it).
    assert [it["command"] for it in body["items"][:2]] == [16, 178]
    assert body["items"][-1]["command"] == 17  # and the mission ends in NAV_LOITER_UNLIM
    for fmt, media in (("wpl", "text/plain"), ("geojson", "application/geo+json"),
                       ("kml", "application/vnd.google-earth.kml+xml")):  # fmt: skip
        exported = api.request("GET", f"/v1/plans/{fig8_job['id']}/export?format={fmt}")
        assert exported.status_code == 200 and exported.headers["content-type"].startswith(media)
        assert exported.headers["content-disposition"].startswith(
            f'attachment; filename="lowobs-{fig8_job["id"]}.'
        )
    assert api.request("GET", f"/v1/plans/{fig8_job['id']}/export?format=gpx").status_code == 422


def test_authentication_comes_before_the_body(api: InProcessClient) -> None:
    anonymous = api.request("POST", "/v1/plans", content=b"not json", headers=NO_AUTH)
    assert anonymous.status_code == 401 and anonymous.headers["www-authenticate"] == "Bearer"
    wrong = api.request("DELETE", "/v1/plans/x", headers={"Authorization": "Bearer nope"})
    assert wrong.status_code == 401
    assert api.request("POST", "/v1/plans", json={"x": 1}, headers=AUTH).status_code == 422


def test_unknown_plans_and_unfinished_ones(api: InProcessClient) -> None:
    missing = api.request("GET", "/v1/plans/none")
    assert missing.status_code == 404 and "plan_id: no plan 'none'" in missing.json()["detail"]
    assert api.request("GET", "/v1/plans/none/mission").status_code == 404
    assert api.request("GET", "/v1/plans/none/uploads").status_code == 404
    assert api.request("GET", "/v1/plans/none/uploads/u").status_code == 404


def test_uploads_off_the_allowlist_are_refused_before_the_plan_is_looked_up(
    api: InProcessClient,
) -> None:
    refused = api.request(
        "POST", "/v1/plans/none/uploads", json={"connection": "udpout:10.0.0.1:14550"},
        headers=AUTH,
    )  # fmt: skip
    assert refused.status_code == 403 and "LOWOBS_UPLOAD_ALLOWLIST" in refused.json()["detail"]
    listed = api.request(
        "POST", "/v1/plans/none/uploads", json={"connection": "udpout:127.0.0.1:9"}, headers=AUTH
    )
    assert listed.status_code == 404  # on the list: now the plan is looked up


def test_a_finished_plan_cannot_be_cancelled(
    api: InProcessClient, fig8_job: dict[str, Any]
) -> None:
    response = api.request("DELETE", f"/v1/plans/{fig8_job['id']}", headers=AUTH)
    assert response.status_code == 409 and "already succeeded" in response.json()["detail"]


def test_scenarios_operations_and_body_limit(api: InProcessClient) -> None:
    assert api.request("GET", "/v1/scenarios").json() == ["fig7", "fig8", "fig9", "sitl"]
    fig9 = api.request("GET", "/v1/scenarios/fig9").json()
    assert fig9 == load_scenario("fig9").model_dump(mode="json")
    assert api.request("GET", "/v1/scenarios/fig10").status_code == 404
    assert api.request("GET", "/healthz").json() == {"status": "ok"}
    assert api.request("GET", "/readyz").json()["status"] == "ready"
    metrics = api.request("GET", "/metrics").text
    assert 'lowobs_http_requests_total{code="200",method="GET",route="/healthz"}' in metrics
    big = api.request("POST", "/v1/plans", content=b"x" * 300_000, headers=AUTH)
    assert big.status_code == 413


def test_the_openapi_schema_describes_the_plan_document(api: InProcessClient) -> None:
    schema = api.request("GET", "/openapi.json").json()
    components = schema["components"]["schemas"]
    assert {"PlanDocument", "LegDocument", "TrajectoryDocument", "MissionView"} <= set(components)
    job = components["JobView"]["properties"]["result"]
    assert {"$ref": "#/components/schemas/PlanDocument"} in job["anyOf"]
    assert components["PlanDocument"]["additionalProperties"] is False


def test_a_vehicles_mission_is_read_set_and_cleared_through_the_api(
    api: InProcessClient, fig8_job: dict[str, Any], vehicle: MockVehicle
) -> None:
    connection = _connection(vehicle)
    upload = api.request(
        "POST", f"/v1/plans/{fig8_job['id']}/uploads", json={"connection": connection},
        headers=AUTH,
    )  # fmt: skip
    assert upload.status_code == 202, upload.text
    deadline = time.monotonic() + 60
    while (done := api.request("GET", upload.headers["location"]).json())["status"] in (
        "queued",
        "running",
    ) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert done["status"] == "succeeded", done["error"]
    # The last transfer (the rally point's read-back), counted to its end.
    rally = done["outcome"]["rally_items"]
    assert done["progress"] == {"stage": "rally verify", "done": rally, "total": rally} and rally
    query = {"connection": connection}

    held = api.request("GET", "/v1/vehicle/mission", params=query)
    assert held.status_code == 200, held.text
    items = held.json()["items"]
    assert [i["command"] for i in items] == [i.command for i in vehicle.mission]
    wpl = api.request("GET", "/v1/vehicle/mission", params={**query, "format": "wpl"})
    with NamedTemporaryFile("w", suffix=".waypoints") as file:
        file.write(wpl.text)
        file.flush()
        assert mavwp.MAVWPLoader().load(file.name) == len(items)
    fence = api.request("GET", "/v1/vehicle/mission", params={**query, "mission_type": "fence"})
    assert len(fence.json()["items"]) == done["outcome"]["fence_items"] > 0

    state = api.request("GET", "/v1/vehicle/state", params=query).json()
    assert state["mode"] == "MANUAL" and state["armed"] is False  # uploaded, not started
    assert state["mission_count"] == len(items) and state["age_s"] < 1.5

    body = {"connection": connection, "seq": 3}
    unsigned = api.request("PUT", "/v1/vehicle/mission/current", json=body, headers=NO_AUTH)
    assert unsigned.status_code == 401
    current = api.request("PUT", "/v1/vehicle/mission/current", json=body, headers=AUTH)
    assert current.json() == {**body, "mission_count": len(items)} and vehicle.current == 3
    beyond = {"connection": connection, "seq": len(items)}
    refused = api.request("PUT", "/v1/vehicle/mission/current", json=beyond, headers=AUTH)
    assert refused.status_code == 422 and refused.json()["detail"].startswith(
        f"seq: got {len(items)}, expected an item of the vehicle's mission, 0..{len(items) - 1}"
    )
    assert vehicle.current == 3

    anonymous = api.request("DELETE", "/v1/vehicle/mission", params=query, headers=NO_AUTH)
    assert anonymous.status_code == 401
    cleared = api.request("DELETE", "/v1/vehicle/mission", params=query, headers=AUTH)
    assert cleared.status_code == 204 and vehicle.mission == []


def test_vehicles_off_the_allowlist_are_never_contacted_and_silent_ones_are_504(
    api: InProcessClient,
) -> None:
    for method, path in (("GET", "/v1/vehicle/mission"), ("GET", "/v1/vehicle/state"),
                         ("DELETE", "/v1/vehicle/mission")):  # fmt: skip
        refused = api.request(
            method, path, params={"connection": "udpout:10.0.0.1:14550"}, headers=AUTH
        )
        assert refused.status_code == 403, (path, refused.text)
        assert "LOWOBS_UPLOAD_ALLOWLIST" in refused.json()["detail"]
    put = api.request(
        "PUT", "/v1/vehicle/mission/current",
        json={"connection": "udpout:10.0.0.1:14550", "seq": 1}, headers=AUTH,
    )  # fmt: skip
    assert put.status_code == 403
    silent = api.request("GET", "/v1/vehicle/state", params={"connection": "udpout:127.0.0.1:9"})
    assert silent.status_code == 504
    assert silent.json()["detail"] == "LinkTimeoutError: timeout: no HEARTBEAT within 1 s"


def test_a_route_file_becomes_a_scenario_ready_to_plan(api: InProcessClient) -> None:
    wpl = (
        "QGC WPL 110\n"
        "0\t1\t0\t16\t0\t0\t0\t0\t35.0\t-117.0\t700.0\t1\n"
        "1\t0\t3\t22\t15\t0\t0\t0\t0\t0\t100\t1\n"
        "2\t0\t3\t16\t0\t0\t0\t0\t34.975\t-117.02\t100\t1\n"
        "3\t0\t3\t16\t0\t0\t0\t0\t34.966\t-117.068\t100\t1\n"
    )
    body = {"format": "wpl", "text": wpl, "base": "sitl", "name": "from MAVProxy"}
    assert (
        api.request("POST", "/v1/scenarios/import", json=body, headers=NO_AUTH).status_code == 401
    )
    imported = api.request("POST", "/v1/scenarios/import", json=body, headers=AUTH)
    assert imported.status_code == 200, imported.text
    scenario = imported.json()["scenario"]
    assert [p["name"] for p in scenario["route"]] == ["H", "W1", "W2"]
    assert scenario["ends"]["takeoff"] is True and scenario["name"] == "from MAVProxy"
    assert imported.json()["notes"][0] == "QGC WPL 110: 2 route points from 3 items"
    created = api.request("POST", "/v1/plans", json=scenario, headers=AUTH)
    assert created.status_code == 202, created.text
    refused = api.request(
        "POST", "/v1/scenarios/import", json={**body, "text": "QGC WPL 100\nbad"}, headers=AUTH
    )
    assert refused.status_code == 422 and refused.json()["detail"].startswith("file: ")
    unknown = api.request("POST", "/v1/scenarios/import", json={**body, "base": "/etc/passwd"},
                          headers=AUTH)  # fmt: skip
    assert unknown.status_code == 422
    assert unknown.json()["detail"].startswith("base: got '/etc/passwd', expected one of")


def test_a_long_poll_answers_when_the_job_ends(api: InProcessClient) -> None:
    created = api.request(
        "POST", "/v1/plans", json=load_scenario("fig9").model_dump(mode="json"), headers=AUTH
    )
    assert created.status_code == 202, created.text
    where = created.headers["location"]
    # Not ended within the wait: the job as it is then, after the wait and not much more.
    t0 = time.monotonic()
    early = api.request("GET", where, params={"wait_s": 0.3, "include_result": False}).json()
    waited_s = time.monotonic() - t0
    assert early["status"] in ("queued", "running") and 0.3 <= waited_s < 1.5, (early, waited_s)
    # Ended: one request, answered as the pool stores the end (woken, not re-read a second on).
    ended = api.request("GET", where, params={"wait_s": 60, "include_result": False}).json()
    late_s = time.time() - ended["finished_at"]
    assert ended["status"] == "succeeded" and ended["result"] is None, ended
    assert ended["progress"]["legs_done"] == ended["progress"]["legs"] == 7
    assert late_s < 0.9, late_s
    too_long = api.request("GET", where, params={"wait_s": 61})
    assert too_long.status_code == 422 and "wait_s" in too_long.text
    t0 = time.monotonic()
    assert api.request("GET", "/v1/plans/none", params={"wait_s": 30}).status_code == 404
    assert time.monotonic() - t0 < 1.0


def test_the_job_watch_wakes_a_waiter_from_another_thread() -> None:
    watch = JobWatch()

    async def wait_and_change() -> tuple[bool, float, bool]:
        loop = asyncio.get_running_loop()
        timer = threading.Timer(0.05, watch.changed, ("job", "succeeded"))
        t0 = loop.time()
        timer.start()
        woken = await watch.changed_within("job", 10.0)
        elapsed = loop.time() - t0
        other = await watch.changed_within("other", 0.05)  # nothing changes it: times out
        return woken, elapsed, other

    woken, elapsed_s, other = asyncio.run(wait_and_change())
    assert woken and elapsed_s < 1.0 and not other
    assert watch._waiting == {}  # every waiter gone once answered
