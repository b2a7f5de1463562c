"""Planning on a real local Ray cluster (a head node and a worker node, one CPU each).

The service runs with ``LOWOBS_EXECUTOR=ray``: its two workers are actors, one per node. Progress,
cancel and the time limit work as with local workers; an actor's process killed mid-job has
its job finished by the other actor, its second attempt.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from planner.scenario import load_scenario
from tests.conftest import AUTH, poll_status, served
from tests.ray_cluster import RayCluster

FINAL = {"succeeded", "failed", "cancelled", "timed_out"}


def there_and_back(name: str) -> dict[str, Any]:
    """A built-in scenario flown to its end and back: twice the legs, twice the time."""
    scenario = load_scenario(name).model_dump(mode="json")
    back = [{**p, "name": f"{p['name']}'"} for p in reversed(scenario["route"][:-1])]
    return {**scenario, "route": [*scenario["route"], *back]}


def busy_actor_pids() -> list[int]:
    """The processes of the actors running a plan now (Ray titles them by the method)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                command = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if command.startswith(b"ray::PlannerActor.plan"):
                pids.append(int(entry.name))
    return pids


def post(client: Any, scenario: dict[str, Any]) -> str:
    response = client.post("/v1/plans", json=scenario, headers=AUTH)
    assert response.status_code == 202, response.text
    return str(response.json()["id"])


def test_ray_workers_plan_report_progress_cancel_and_survive_a_killed_actor(
    ray_cluster: RayCluster, tmp_path: Path
) -> None:
    with served(tmp_path, "", (), LOWOBS_EXECUTOR="ray", **ray_cluster.env) as client:
        fig9 = load_scenario("fig9").model_dump(mode="json")
        done = post(client, fig9)
        progress: list[dict[str, Any]] = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            job = client.get(f"/v1/plans/{done}").json()
            progress.append(job["progress"])
            if job["status"] in FINAL:
                break
            time.sleep(0.1)
        assert job["status"] == "succeeded" and job["attempts"] == 1, job
        assert len(job["result"]["legs"]) == 7  # fig9: six legs out and the one home
        assert any(p.get("legs_done", 0) >= 1 for p in progress), progress
        # Cancelled mid-job: the actor stops at its next multi-start.
        long = post(client, there_and_back("fig9"))
        poll_status(client, f"/v1/plans/{long}", {"running", *FINAL}, 30)
        time.sleep(1.0)
        assert client.delete(f"/v1/plans/{long}", headers=AUTH).status_code == 200
        cancelled = poll_status(client, f"/v1/plans/{long}", FINAL, 30)
        assert cancelled["status"] == "cancelled", cancelled
        # An actor's process killed mid-job: the other actor plans it, its second start.
        victim = post(client, there_and_back("fig9"))
        poll_status(client, f"/v1/plans/{victim}", {"running", *FINAL}, 30)
        deadline = time.monotonic() + 30
        while not (pids := busy_actor_pids()) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert len(pids) == 1, pids
        os.kill(pids[0], signal.SIGKILL)
        job = poll_status(client, f"/v1/plans/{victim}", FINAL, 180)
        assert job["status"] == "succeeded" and job["attempts"] == 2, job
        # The pool replaced the dead actor: both workers again.
        ready = poll_status(client, "/readyz", {"ready"}, 60)
        assert ready["workers"] is True


def test_a_ray_job_past_its_time_limit_is_timed_out(
    ray_cluster: RayCluster, tmp_path: Path
) -> None:
    with served(
        tmp_path, "", (), LOWOBS_EXECUTOR="ray", LOWOBS_JOB_TIME_LIMIT_S="2", **ray_cluster.env
    ) as client:
        job_id = post(client, there_and_back("fig9"))
        job = poll_status(client, f"/v1/plans/{job_id}", FINAL, 60)
        assert job["status"] == "timed_out" and "time limit of 2 s" in job["error"], job


def test_a_batch_study_plans_on_ray_tasks(ray_cluster: RayCluster, tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "service.cli", "batch", "fig7", "--count", "6", "--seed", "4",
         "--radar-sigma-km", "3", "--executor", "ray", "--workers", "2",
         "--out", str(tmp_path / "out")],
        env={**os.environ, **ray_cluster.env}, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert "6 of 6 planned" in done.stdout
    summary = json.loads((tmp_path / "out/summary.json").read_text())
    assert summary["succeeded"] == 6 and summary["nominal_route_expected_detections"]["n"] == 6
