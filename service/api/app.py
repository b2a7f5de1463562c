"""The lowobs HTTP API (FastAPI, versioned under /v1): the app factory.

Planning jobs go to :class:`service.jobs.PlanningPool` (worker processes); uploads to
:class:`service.upload_jobs.UploadQueue` (threads: they wait on sockets, not the CPU) and may
only target connections on the operator's allowlist. Jobs and uploads live in the
:class:`service.store.Store`; a restart re-queues what was interrupted. Mutating endpoints need
the bearer token. The endpoints are in ``service.api.routes``, one router per resource.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from planner.leg.solver_processes import solver_workers
from service.api.deps import ServiceState, token_scope
from service.api.observability import BodySizeLimit, Metrics, configure_logging, request_context
from service.api.routes import batches as batch_routes
from service.api.routes import (
    live,
    missions,
    operations,
    plans,
    scenarios,
    uploads,
    vehicle,
    web,
)
from service.batches import BatchQueue
from service.job_watch import JobWatch
from service.jobs import PlanningPool, QueueFullError
from service.live.manager import LiveMissions
from service.mavlink.conversion import ConversionError
from service.replica import Replica
from service.settings import Settings
from service.store import STORE_ERRORS, Store, open_store
from service.study_runner import StudyRunner
from service.upload_jobs import UploadQueue

log = logging.getLogger("lowobs.api")


def create_app(
    settings: Settings | None = None, store: Store | None = None, pool: PlanningPool | None = None
) -> FastAPI:
    """Build the app (settings from the environment, the store they name and a pool by default).

    The pool's workers start with the app's lifespan (and stop with it), after this replica has
    taken over what a previous process (or, on a shared store, a dead replica) left running;
    the solver workers of the live missions' re-plans (:mod:`planner.leg.solver_processes`)
    start before everything and stop after it.
    """
    settings = settings or Settings()
    configure_logging(settings.log_level)
    if store is None:
        url = settings.database_url
        store = open_store(
            url.get_secret_value() if url else None, settings.database_path, settings.new_store
        )
    metrics = Metrics()
    pool = pool or PlanningPool(
        store, settings.workers, settings.queue_size, settings.job_time_limit_s,
        executor=settings.executor,
    )  # fmt: skip
    watch = JobWatch()

    def job_changed(job_id: str, status: str) -> None:
        metrics.job_changed(job_id, status)
        watch.changed(job_id, status)

    pool.on_change = job_changed
    upload_queue = UploadQueue(
        store, on_finish=lambda upload_id, status: metrics.uploads.labels(status).inc()
    )
    live_missions = LiveMissions(store, settings.signing_key)
    batches = BatchQueue(store, StudyRunner(settings.executor, settings.batch_workers))
    replica = Replica(
        store, settings.replica_stale_s, lambda: live_missions.recover(settings.replica_stale_s)
    )

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # The live missions' re-plans (plans are solved in the planning pool's processes) solve
        # in worker processes, not under the lock the event loop and the listeners hold.
        with solver_workers():
            replica.join()
            pool.start()
            stale_s = settings.replica_stale_s if store.shared else 0.0
            for mission_id in live_missions.recover(stale_s):
                log.warning("live mission taken up again after a restart",
                            extra={"mission_id": mission_id})  # fmt: skip
            replica.start()
            batches.start()
            yield
            replica.stop_taking_over()
            batches.shutdown()
            live_missions.shutdown()
            pool.shutdown()
            upload_queue.shutdown()
            replica.leave()  # after the pool: its running jobs stay running, for whoever takes them

    app = FastAPI(
        title="lowobs",
        version="1.0.0",
        summary="Low-observable trajectory planning and MAVLink mission upload",
        lifespan=lifespan,
    )
    app.state.lowobs = ServiceState(
        settings, store, pool, upload_queue, metrics, live_missions, watch, batches
    )
    app.add_middleware(
        BodySizeLimit, limit=settings.max_request_bytes, timeout_s=settings.request_body_timeout_s
    )
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["*"],
            allow_headers=["Authorization", "Content-Type"],
        )  # fmt: skip
    app.middleware("http")(
        request_context(metrics, lambda authorization: token_scope(settings, authorization))
    )
    for module in (plans, missions, uploads, live, vehicle, scenarios, batch_routes, operations,
                   web):  # fmt: skip
        app.include_router(module.router)
    app.mount("/static", StaticFiles(directory=web.STATIC_DIR), name="static")

    @app.exception_handler(ConversionError)
    async def conversion_refused(request: Request, exc: ConversionError) -> JSONResponse:
        """Return a plan that must not become a mission (a failed leg): 409."""
        return JSONResponse({"detail": str(exc)}, status_code=409)

    async def store_unavailable(request: Request, exc: Exception) -> JSONResponse:
        """Answer 503 with Retry-After: the store cannot be written now (locked, full)."""
        log.error("store error: %s", exc)
        return JSONResponse(
            {"detail": f"store: unavailable ({type(exc).__name__}); retry shortly"},
            status_code=503, headers={"Retry-After": "5"},
        )  # fmt: skip

    for error in STORE_ERRORS:
        app.add_exception_handler(error, store_unavailable)

    @app.exception_handler(QueueFullError)
    async def queue_full(request: Request, exc: QueueFullError) -> JSONResponse:
        """No room for another job: 429 with Retry-After."""
        return JSONResponse(
            {"detail": str(exc)}, status_code=429, headers={"Retry-After": str(exc.retry_after_s)}
        )

    return app
