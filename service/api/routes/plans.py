"""Planning jobs: create, read, cancel."""

from __future__ import annotations

import logging
import time
from typing import Annotated

from fastapi import APIRouter, Body, HTTPException, Query, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import PlainTextResponse

from planner.scenario import BUILTIN_SCENARIOS, Scenario, load_scenario
from service.api.deps import (
    Authorized,
    JobDep,
    MetricsDep,
    PoolDep,
    Readable,
    StoreDep,
    WatchDep,
)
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


#: A long poll re-reads the store at least this often (s): a job another replica runs on a shared
#: store changes without this process's pool hearing of it.
WAIT_REREAD_S = 1.0


@router.get("/{plan_id}", response_model=JobView, responses={404: {}})
async def get_plan(
    plan_id: str,
    store: StoreDep,
    watch: WatchDep,
    include_result: bool = True,
    wait_s: Annotated[float, Query(ge=0.0, le=60.0)] = 0.0,
) -> JobView:
    """Return status, progress (legs and multi-starts done of total) and the plan document.

    With ``wait_s``, a long poll: the answer comes when the job has ended (succeeded, failed,
    cancelled, timed out), or after ``wait_s`` with the job as it is then; one request where
    polling would send one every fraction of a second.
    """
    deadline = time.monotonic() + wait_s
    while True:
        job = await run_in_threadpool(store.get_job, plan_id)
        if job is None:
            raise HTTPException(404, f"plan_id: no plan {plan_id!r}")
        left = deadline - time.monotonic()
        if job.status in FINAL_JOB_STATUSES or left <= 0.0:
            return await run_in_threadpool(JobView.of, job, include_result)
        # A change between the read above and this wait is seen at the next re-read.
        await watch.changed_within(plan_id, min(left, WAIT_REREAD_S))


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
