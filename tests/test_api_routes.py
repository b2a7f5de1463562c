"""The API in process: the app served over httpx's ASGI transport, its lifespan run, a real pool.

Fast checks of each router (the real-uvicorn tests in test_service.py stay for the process-level
behaviour: restarts, signals, the access log).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from pydantic import SecretStr

from planner.scenario import load_scenario
from service.api.app import create_app
from service.settings import Settings

TOKEN = "in-process-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


class InProcessClient:
    """A synchronous face on an ``httpx.AsyncClient`` bound to the app, in one event loop."""

    def __init__(self, app: Any) -> None:
        self.runner = asyncio.Runner()
        self.app = app
        self.client = httpx.AsyncClient(
            transport=httpx.ASGITransport(app=app), base_url="http://lowobs.test"
        )
        self._lifespan = app.router.lifespan_context(app)
        self.runner.run(self._lifespan.__aenter__())

    def request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        """Send one request and return its response."""
        response: httpx.Response = self.runner.run(self.client.request(method, path, **kwargs))
        return response

    def close(self) -> None:
        """Run the lifespan's shutdown and close the loop."""
        self.runner.run(self._lifespan.__aexit__(None, None, None))
        self.runner.run(self.client.aclose())
        self.runner.close()


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[InProcessClient]:
    data = Path(tmp_path_factory.mktemp("api"))
    settings = Settings(
        api_token=SecretStr(TOKEN), data_dir=data, workers=1, queue_size=4,
        upload_allowlist=["udpout:127.0.0.1:9"], max_request_bytes=200_000,
    )  # fmt: skip
    client = InProcessClient(create_app(settings))
    try:
        yield client
    finally:
        client.close()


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
    assert body["items"][0]["command"] == 178  # DO_CHANGE_SPEED before the first waypoint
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
    anonymous = api.request("POST", "/v1/plans", content=b"not json")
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
