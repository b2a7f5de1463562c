"""Planning jobs: create, read, cancel."""

from __future__ import annotations

import logging
from typing import Annotated

from fastapi import APIRouter, Body, HTTPException, Response
from fastapi.responses import PlainTextResponse

from planner.scenario import BUILTIN_SCENARIOS, Scenario, load_scenario
from service.api.deps import Authorized, JobDep, MetricsDep, PoolDep, Readable, StoreDep
from service.api.schemas import JobCreated, JobView
from service.api.strict_json import StrictJSONRoute
from service.store import FINAL_JOB_STATUSES

log = logging.getLogger("lowobs.api")
router = APIRouter(
    prefix="/v1/plans", tags=["plans"], route_class=StrictJSONRoute, dependencies=Readable
)

_EXAMPLES = {
    name: {"summary": f"the paper's {name} experiment", "value": load_scenario(name).model_dump()}
    for name in BUILTIN_SCENARIOS
}


@router.post(
    "", status_code=202, response_model=JobCreated, dependencies=Authorized,
    responses={429: {"description": "queue full; see Retry-After"}, 401: {}, 413: {}},
)  # fmt: skip
def create_plan(
    scenario: Annotated[Scenario, Body(openapi_examples=_EXAMPLES)],
    response: Response,
    store: StoreDep,
    pool: PoolDep,
    metrics: MetricsDep,
) -> JobCreated:
    """Queue a planning job for the scenario document (the same one `lowobs plan` reads)."""
    with pool.admission():  # QueueFullError -> 429 (the app's handler)
        job = store.create_job(scenario.model_dump(mode="json"))
        pool.submit(job.id)
    metrics.queue_depth.set(pool.depth()[0])
    location = f"/v1/plans/{job.id}"
    response.headers["Location"] = location
    log.info("job queued", extra={"job_id": job.id, "status": "queued"})
    return JobCreated(id=job.id, status=job.status, location=location)


@router.get("/{plan_id}", response_model=JobView)
def get_plan(job: JobDep, include_result: bool = True) -> JobView:
    """Return status, progress (legs and multi-starts done of total) and the plan document."""
    return JobView.of(job, include_result)


@router.get("/{plan_id}/solver-output", response_class=PlainTextResponse)
def get_solver_output(job: JobDep) -> PlainTextResponse:
    """Return what the solver printed during the job (its last 64 KiB; empty while it runs).

    IPOPT's own output (``solver.ipopt.print_level``) is kept with its job, never in the
    service's log.
    """
    return PlainTextResponse(job.solver_output or "")


@router.delete("/{plan_id}", response_model=JobView, dependencies=Authorized)
def cancel_plan(job: JobDep, store: StoreDep, pool: PoolDep) -> JobView:
    """Cancel a queued or running job (a finished one is left as it is: 409)."""
    if job.status in FINAL_JOB_STATUSES:
        raise HTTPException(409, f"plan {job.id}: already {job.status}")
    pool.cancel(job.id)
    cancelled = store.get_job(job.id)
    assert cancelled is not None  # jobs are never deleted
    return JobView.of(cancelled, with_result=False)
