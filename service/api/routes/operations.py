"""Liveness, readiness and metrics."""

from __future__ import annotations

from fastapi import APIRouter, Response
from fastapi.responses import JSONResponse, PlainTextResponse
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from service.api.deps import MetricsDep, PoolDep, StoreDep
from service.api.strict_json import StrictJSONRoute

router = APIRouter(tags=["operations"], route_class=StrictJSONRoute)


@router.get("/healthz")
def healthz() -> dict[str, str]:
    """Report that the process answers."""
    return {"status": "ok"}


@router.get("/readyz")
def readyz(store: StoreDep, pool: PoolDep) -> JSONResponse:
    """Report whether the workers are alive and the store reachable, and which replica this is."""
    try:
        store.jobs_with_status("running")
        store_ok = True
    except Exception:  # any store failure means not ready
        store_ok = False
    # A store that answers reads can still refuse writes (another process holding its lock):
    # the pool's own store error says so.
    store_ok = store_ok and pool.store_error is None
    ok = store_ok and pool.ready
    return JSONResponse(
        {
            "status": "ready" if ok else "not ready", "workers": pool.ready, "store": store_ok,
            "store_error": pool.store_error, "replica": store.replica_id,
        },
        status_code=200 if ok else 503,
    )  # fmt: skip


@router.get("/metrics", response_class=PlainTextResponse)
def metrics(metrics: MetricsDep, pool: PoolDep) -> Response:
    """Return the Prometheus metrics."""
    queued, running = pool.depth()
    metrics.queue_depth.set(queued)
    metrics.jobs_running.set(running)
    return Response(generate_latest(metrics.registry), media_type=CONTENT_TYPE_LATEST)
