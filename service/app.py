"""The lowobs HTTP API (FastAPI, versioned under /v1).

Planning jobs go to :class:`service.jobs.PlanningPool` (worker processes); uploads run in a small
thread pool (they wait on sockets, not the CPU) and may only target connections on the operator's
allowlist. Jobs and uploads live in the :class:`service.store.Store`; a restart re-queues what was
interrupted. Mutating endpoints need the bearer token.
"""

from __future__ import annotations

import contextvars
import json
import logging
import secrets
import time
import uuid
from collections.abc import AsyncIterator, Awaitable, Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Annotated, Any, Literal

from fastapi import Body, Depends, FastAPI, HTTPException, Query, Request, Response
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse, PlainTextResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    generate_latest,
)
from pydantic import BaseModel, ConfigDict, Field
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from planner.scenario import BUILTIN_SCENARIOS, Scenario, load_scenario
from service.jobs import PlanningPool, QueueFullError
from service.mavlink_link import MavlinkError
from service.mission_export import EXPORT_FORMATS, export_text
from service.mission_items import ConversionError, ConversionOptions, PlannedTrack, convert_plan
from service.settings import Settings
from service.store import FINAL_JOB_STATUSES, JobRecord, SQLiteStore, Store, UploadRecord
from service.upload import UploadRequest, upload_plan

log = logging.getLogger("lowobs.api")
request_id_var: contextvars.ContextVar[str] = contextvars.ContextVar("request_id", default="-")


class JsonLogFormatter(logging.Formatter):
    """One JSON object per line, with the request id and any job/upload id passed as extra."""

    def format(self, record: logging.LogRecord) -> str:
        """Return the record as a JSON line."""
        entry: dict[str, Any] = {
            "ts": round(record.created, 3),
            "level": record.levelname,
            "logger": record.name,
            "msg": record.getMessage(),
            "request_id": request_id_var.get(),
        }
        for key in ("job_id", "upload_id", "status", "path", "code", "duration_ms"):
            if hasattr(record, key):
                entry[key] = getattr(record, key)
        return json.dumps(entry)


def configure_logging(level: str) -> None:
    """Send lowobs' logs to stderr as JSON lines."""
    handler = logging.StreamHandler()
    handler.setFormatter(JsonLogFormatter())
    root = logging.getLogger("lowobs")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


class BodySizeLimit:
    """ASGI middleware: 413 for bodies over ``limit`` bytes (declared or streamed)."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Count the body as it arrives and refuse it past the limit."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers", [])).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            await self._refuse(send)
            return
        seen = 0

        async def counted() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise _TooLargeError
            return message

        try:
            await self.app(scope, counted, send)
        except _TooLargeError:
            await self._refuse(send)

    async def _refuse(self, send: Send) -> None:
        body = json.dumps(
            {"detail": f"request body: larger than {self.limit} bytes, expected at most that"}
        ).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json")]})  # fmt: skip
        await send({"type": "http.response.body", "body": body})


class _TooLargeError(Exception):
    pass


# -- response and request models ---------------------------------------------------------------
class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class JobCreated(_Strict):
    """The answer to POST /v1/plans."""

    id: str
    status: str
    location: str


class JobView(_Strict):
    """A planning job: status, progress, and when done its result with metrics."""

    id: str
    status: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    created_at: float
    started_at: float | None
    finished_at: float | None
    attempts: int
    progress: dict[str, Any]
    error: str | None
    result: dict[str, Any] | None = None


class UploadIn(_Strict):
    """What to upload where."""

    connection: Annotated[str, Field(examples=["udpout:127.0.0.1:14550"])]
    profile: Literal["ardupilot", "px4"] = "ardupilot"
    verify: bool = True
    start: bool = False
    tolerance_m: Annotated[float, Field(gt=0, le=10_000)] = 100.0


class UploadView(_Strict):
    """An upload: request, status and outcome."""

    id: str
    job_id: str
    status: Literal["queued", "running", "succeeded", "failed"]
    request: dict[str, Any]
    created_at: float
    finished_at: float | None
    outcome: dict[str, Any] | None
    error: str | None


def _job_view(job: JobRecord, with_result: bool = True) -> JobView:
    return JobView(
        id=job.id, status=job.status, created_at=job.created_at, started_at=job.started_at,
        finished_at=job.finished_at, attempts=job.attempts, progress=job.progress,
        error=job.error, result=job.result if with_result else None,
    )  # fmt: skip


def _upload_view(upload: UploadRecord) -> UploadView:
    return UploadView(**upload.__dict__)


_bearer = HTTPBearer(auto_error=False)
_MUTATING = frozenset({"POST", "PUT", "PATCH", "DELETE"})


def token_ok(settings: Settings, authorization: str | None) -> bool:
    """Whether an Authorization header carries the service's bearer token.

    Compared with :func:`secrets.compare_digest` (time independent of where the strings differ);
    with no token configured nothing passes.
    """
    expected = settings.api_token.get_secret_value() if settings.api_token else ""
    scheme, _, given = (authorization or "").partition(" ")
    return (
        bool(expected)
        and scheme.lower() == "bearer"
        and secrets.compare_digest(given.strip().encode(), expected.encode())
    )


def _unauthorized() -> JSONResponse:
    return JSONResponse(
        {"detail": "Authorization: a valid bearer token is required"},
        status_code=401,
        headers={"WWW-Authenticate": "Bearer"},
    )


def require_token(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """Dependency of the mutating endpoints (also declares the scheme in OpenAPI)."""
    if not token_ok(request.app.state.settings, request.headers.get("authorization")):
        raise HTTPException(
            401, "Authorization: a valid bearer token is required",
            headers={"WWW-Authenticate": "Bearer"},
        )  # fmt: skip


_EXAMPLES = {
    name: {"summary": f"the paper's {name} experiment", "value": load_scenario(name).model_dump()}
    for name in BUILTIN_SCENARIOS
}


def create_app(settings: Settings | None = None, store: Store | None = None) -> FastAPI:
    """Build the app (settings from the environment by default)."""
    settings = settings or Settings()
    configure_logging(settings.log_level)
    store = store or SQLiteStore(settings.database_path)
    registry = CollectorRegistry()
    requests_total = Counter(
        "lowobs_http_requests", "HTTP requests", ["method", "route", "code"], registry=registry
    )
    jobs_total = Counter("lowobs_jobs", "job status changes", ["status"], registry=registry)
    queue_gauge = Gauge("lowobs_queue_depth", "jobs waiting for a worker", registry=registry)
    running_gauge = Gauge("lowobs_jobs_running", "jobs being planned", registry=registry)
    uploads_total = Counter("lowobs_uploads", "finished uploads", ["status"], registry=registry)

    def on_change(job_id: str, status: str) -> None:
        jobs_total.labels(status).inc()
        log.info("job %s", status, extra={"job_id": job_id, "status": status})

    pool = PlanningPool(
        store, settings.workers, settings.queue_size, settings.job_time_limit_s, on_change
    )
    uploads = ThreadPoolExecutor(max_workers=4, thread_name_prefix="upload")

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        requeued, failed = store.recover()
        for job_id in requeued:
            log.warning("job re-queued after a restart", extra={"job_id": job_id})
        for job_id in failed:
            log.warning("job failed: interrupted too often", extra={"job_id": job_id})
        pool.start()
        yield
        pool.shutdown()
        uploads.shutdown(wait=False, cancel_futures=True)

    app = FastAPI(
        title="lowobs",
        version="1.0.0",
        summary="Low-observable trajectory planning and MAVLink mission upload",
        lifespan=lifespan,
    )
    app.state.settings, app.state.store, app.state.pool = settings, store, pool
    app.add_middleware(BodySizeLimit, limit=settings.max_request_bytes)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["*"],
            allow_headers=["Authorization", "Content-Type"],
        )  # fmt: skip

    @app.middleware("http")
    async def request_context(
        request: Request, call_next: Callable[[Request], Awaitable[Response]]
    ) -> Response:
        rid = request.headers.get("x-request-id") or uuid.uuid4().hex[:16]
        token = request_id_var.set(rid)
        started = time.perf_counter()
        try:
            # Authentication before anything reads the body: 401, never a 422 that would tell
            # an anonymous caller about the document's shape.
            if (
                request.method in _MUTATING
                and request.url.path.startswith("/v1/")
                and not token_ok(settings, request.headers.get("authorization"))
            ):
                response: Response = _unauthorized()
            else:
                response = await call_next(request)
            route = request.scope.get("route")
            route_path = getattr(route, "path", "unmatched")
            requests_total.labels(request.method, route_path, str(response.status_code)).inc()
            response.headers["X-Request-ID"] = rid
            log.info(  # inside the context, so the access line carries the request id
                "%s %s", request.method, request.url.path,
                extra={"path": route_path, "code": response.status_code,
                       "duration_ms": round(1000 * (time.perf_counter() - started), 2)},
            )  # fmt: skip
        finally:
            request_id_var.reset(token)
        return response

    def get_job_or_404(plan_id: str) -> JobRecord:
        job = store.get_job(plan_id)
        if job is None:
            raise HTTPException(404, f"plan_id: no plan {plan_id!r}")
        return job

    def planned_track(job: JobRecord) -> PlannedTrack:
        if job.status != "succeeded" or job.result is None:
            raise HTTPException(
                409, f"plan {job.id}: status is {job.status!r}, expected 'succeeded'"
            )
        return PlannedTrack.from_json(job.result)

    # -- plans -----------------------------------------------------------------------------------
    @app.post(
        "/v1/plans", status_code=202, response_model=JobCreated, tags=["plans"],
        dependencies=[Depends(require_token)],
        responses={429: {"description": "queue full; see Retry-After"}, 401: {}, 413: {}},
    )  # fmt: skip
    def create_plan(
        scenario: Annotated[Scenario, Body(openapi_examples=_EXAMPLES)], response: Response
    ) -> JobCreated | JSONResponse:
        """Queue a planning job for the scenario document (the same one `lowobs plan` reads)."""
        try:
            pool.admit()
        except QueueFullError as full:
            return JSONResponse(
                {"detail": str(full)}, status_code=429,
                headers={"Retry-After": str(full.retry_after_s)},
            )  # fmt: skip
        job = store.create_job(scenario.model_dump(mode="json"))
        pool.submit(job.id)
        queue_gauge.set(pool.depth()[0])
        location = f"/v1/plans/{job.id}"
        response.headers["Location"] = location
        log.info("job queued", extra={"job_id": job.id, "status": "queued"})
        return JobCreated(id=job.id, status=job.status, location=location)

    @app.get("/v1/plans/{plan_id}", response_model=JobView, tags=["plans"])
    def get_plan(plan_id: str, include_result: bool = True) -> JobView:
        """Return status, progress (legs and multi-starts done of total) and the result."""
        return _job_view(get_job_or_404(plan_id), include_result)

    @app.delete(
        "/v1/plans/{plan_id}", response_model=JobView, tags=["plans"],
        dependencies=[Depends(require_token)],
    )  # fmt: skip
    def cancel_plan(plan_id: str) -> JobView:
        """Cancel a queued or running job (a finished one is left as it is: 409)."""
        job = get_job_or_404(plan_id)
        if job.status in FINAL_JOB_STATUSES:
            raise HTTPException(409, f"plan {plan_id}: already {job.status}")
        pool.cancel(plan_id)
        return _job_view(get_job_or_404(plan_id), with_result=False)

    @app.get("/v1/plans/{plan_id}/mission", tags=["missions"])
    def get_mission(
        plan_id: str,
        profile: Literal["ardupilot", "px4"] = "ardupilot",
        tolerance_m: Annotated[float, Query(gt=0, le=10_000)] = 100.0,
    ) -> dict[str, Any]:
        """Return the MISSION_ITEM_INT items of a succeeded plan, and the route's detection."""
        track = planned_track(get_job_or_404(plan_id))
        try:
            conversion = convert_plan(track, ConversionOptions(profile, tolerance_m))
        except ConversionError as exc:
            raise HTTPException(409, str(exc)) from exc
        return {
            "profile": profile,
            "tolerance_m": tolerance_m,
            "max_deviation_m": conversion.max_deviation_m,
            "items": [item.__dict__ for item in conversion.items],
            "waypoint_metrics": conversion.waypoint_metrics.to_json(),
            "track_metrics": conversion.track_metrics.to_json(),
        }

    @app.get("/v1/plans/{plan_id}/export", tags=["missions"], response_class=Response)
    def export_plan(
        plan_id: str,
        format: Literal["wpl", "plan", "geojson", "png"] = "wpl",
        profile: Literal["ardupilot", "px4"] = "ardupilot",
    ) -> Response:
        """Export the plan as a QGC WPL file, a QGroundControl .plan, GeoJSON or a PNG."""
        track = planned_track(get_job_or_404(plan_id))
        if format == "png":
            from planner.plots import plot_flight

            with TemporaryDirectory() as tmp:
                path = plot_flight(track.scenario, track.samples, Path(tmp) / "plan.png")
                return Response(path.read_bytes(), media_type="image/png")
        assert format in EXPORT_FORMATS
        try:
            conversion = convert_plan(track, ConversionOptions(profile))
        except ConversionError as exc:
            raise HTTPException(409, str(exc)) from exc
        media = {"wpl": "text/plain", "plan": "application/json", "geojson": "application/geo+json"}
        return Response(export_text(track, conversion, format), media_type=media[format])

    # -- uploads ---------------------------------------------------------------------------------
    def run_upload(upload_id: str, track: PlannedTrack, request: UploadIn) -> None:
        store.update_upload(upload_id, status="running")
        try:
            outcome = upload_plan(
                track,
                UploadRequest(
                    request.connection, request.profile, request.tolerance_m, request.verify,
                    request.start, heartbeat_timeout_s=settings.upload_heartbeat_timeout_s,
                ),
            )  # fmt: skip
        except (MavlinkError, ConversionError, OSError, ValueError) as exc:
            store.update_upload(
                upload_id, status="failed", finished_at=time.time(),
                error=f"{type(exc).__name__}: {exc}",
            )  # fmt: skip
            uploads_total.labels("failed").inc()
            log.warning("upload failed: %s", exc, extra={"upload_id": upload_id})
            return
        store.update_upload(
            upload_id, status="succeeded", finished_at=time.time(), outcome=outcome.to_json()
        )
        uploads_total.labels("succeeded").inc()
        log.info("upload succeeded", extra={"upload_id": upload_id})

    @app.post(
        "/v1/plans/{plan_id}/uploads", status_code=202, response_model=UploadView,
        tags=["uploads"], dependencies=[Depends(require_token)],
        responses={403: {"description": "connection not on the allowlist"}},
    )  # fmt: skip
    def create_upload(plan_id: str, body: UploadIn, response: Response) -> UploadView:
        """Upload the plan's mission to a vehicle on the allowlist (a job; poll its status)."""
        # The allowlist is checked before anything else: no socket for a connection off it.
        if body.connection not in settings.upload_allowlist:
            raise HTTPException(
                403, f"connection: {body.connection!r} is not on LOWOBS_UPLOAD_ALLOWLIST"
            )
        track = planned_track(get_job_or_404(plan_id))
        upload = store.create_upload(plan_id, body.model_dump())
        uploads.submit(run_upload, upload.id, track, body)
        response.headers["Location"] = f"/v1/plans/{plan_id}/uploads/{upload.id}"
        return _upload_view(upload)

    @app.get("/v1/plans/{plan_id}/uploads", response_model=list[UploadView], tags=["uploads"])
    def list_uploads(plan_id: str) -> list[UploadView]:
        """List every upload of a plan: what went to which vehicle, when, with what outcome."""
        get_job_or_404(plan_id)
        return [_upload_view(u) for u in store.uploads_of(plan_id)]

    @app.get("/v1/plans/{plan_id}/uploads/{upload_id}", response_model=UploadView, tags=["uploads"])
    def get_upload(plan_id: str, upload_id: str) -> UploadView:
        """Return one upload's status and outcome."""
        upload = store.get_upload(upload_id)
        if upload is None or upload.job_id != plan_id:
            raise HTTPException(404, f"upload_id: no upload {upload_id!r} of plan {plan_id!r}")
        return _upload_view(upload)

    # -- scenarios and operations ----------------------------------------------------------------
    @app.get("/v1/scenarios", tags=["scenarios"])
    def list_scenarios() -> list[str]:
        """List the built-in scenarios."""
        return list(BUILTIN_SCENARIOS)

    @app.get("/v1/scenarios/{name}", tags=["scenarios"])
    def get_scenario(name: str) -> dict[str, Any]:
        """Return a built-in scenario document, ready to POST to /v1/plans."""
        if name not in BUILTIN_SCENARIOS:
            raise HTTPException(
                404, f"name: got {name!r}, expected one of {list(BUILTIN_SCENARIOS)}"
            )
        return load_scenario(name).model_dump(mode="json")

    @app.get("/healthz", tags=["operations"])
    def healthz() -> dict[str, str]:
        """Report that the process answers."""
        return {"status": "ok"}

    @app.get("/readyz", tags=["operations"])
    def readyz() -> JSONResponse:
        """Report whether the workers are alive and the store reachable."""
        try:
            store.jobs_with_status("running")
            store_ok = True
        except Exception:  # any store failure means not ready
            store_ok = False
        ok = store_ok and pool.ready
        return JSONResponse(
            {"status": "ready" if ok else "not ready", "workers": pool.ready, "store": store_ok},
            status_code=200 if ok else 503,
        )

    @app.get("/metrics", tags=["operations"], response_class=PlainTextResponse)
    def metrics() -> Response:
        """Return the Prometheus metrics."""
        queued, running = pool.depth()
        queue_gauge.set(queued)
        running_gauge.set(running)
        return Response(generate_latest(registry), media_type=CONTENT_TYPE_LATEST)

    return app
