"""What the API tells its operators: JSON logs with request ids, Prometheus metrics, body limits."""

from __future__ import annotations

import asyncio
import contextvars
import json
import logging
import time
import uuid
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from fastapi import Request, Response
from fastapi.responses import JSONResponse
from prometheus_client import CollectorRegistry, Counter, Gauge
from starlette.types import ASGIApp, Message, Receive, Scope, Send

log = logging.getLogger("lowobs.api")
request_id_var: contextvars.ContextVar[str] = contextvars.ContextVar("request_id", default="-")


#: What every LogRecord holds; anything else on a record came as ``extra`` and is logged.
_RECORD_FIELDS = frozenset(logging.LogRecord("", 0, "", 0, "", None, None).__dict__) | {
    "message", "asctime", "taskName",
}  # fmt: skip


class JsonLogFormatter(logging.Formatter):
    """One JSON object per line, with the request id and every field passed as ``extra``."""

    def format(self, record: logging.LogRecord) -> str:
        """Return the record as a JSON line."""
        entry: dict[str, Any] = {
            "ts": round(record.created, 3),
            "level": record.levelname,
            "logger": record.name,
            "msg": record.getMessage(),
            "request_id": request_id_var.get(),
        }
        for key, value in record.__dict__.items():
            if key not in _RECORD_FIELDS:
                entry[key] = value
        return json.dumps(entry, default=str)


def configure_logging(level: str) -> None:
    """Send lowobs' logs to stderr as JSON lines."""
    handler = logging.StreamHandler()
    handler.setFormatter(JsonLogFormatter())
    root = logging.getLogger("lowobs")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


@dataclass
class Metrics:
    """The service's Prometheus metrics, in a registry of their own (one per app)."""

    registry: CollectorRegistry = field(default_factory=CollectorRegistry)

    def __post_init__(self) -> None:
        r = self.registry
        self.requests = Counter(
            "lowobs_http_requests", "HTTP requests", ["method", "route", "code"], registry=r
        )
        self.jobs = Counter("lowobs_jobs", "job status changes", ["status"], registry=r)
        self.queue_depth = Gauge("lowobs_queue_depth", "jobs waiting for a worker", registry=r)
        self.jobs_running = Gauge("lowobs_jobs_running", "jobs being planned", registry=r)
        self.uploads = Counter("lowobs_uploads", "finished uploads", ["status"], registry=r)

    def job_changed(self, job_id: str, status: str) -> None:
        """Count and log a job's status change (the planning pool's callback)."""
        self.jobs.labels(status).inc()
        log.info("job %s", status, extra={"job_id": job_id, "status": status})


def unauthorized() -> JSONResponse:
    """Return the 401 of a mutating request without the bearer token."""
    return JSONResponse(
        {"detail": "Authorization: a valid bearer token is required"},
        status_code=401,
        headers={"WWW-Authenticate": "Bearer"},
    )


_MUTATING = frozenset({"POST", "PUT", "PATCH", "DELETE"})
CallNext = Callable[[Request], Awaitable[Response]]


def request_context(
    metrics: Metrics, scope_of: Callable[[str | None], str | None]
) -> Callable[[Request, CallNext], Awaitable[Response]]:
    """HTTP middleware: request id, authentication before the body is read, access log, metrics.

    Under ``/v1`` a mutating request needs the write token and any other a read or the write
    token (``scope_of`` says which an Authorization header carries). An exception no handler
    took is a logged, counted 500, never a request missing from the log and the metrics.
    """

    async def middleware(request: Request, call_next: CallNext) -> Response:
        rid = request.headers.get("x-request-id") or uuid.uuid4().hex[:16]
        token = request_id_var.set(rid)
        started = time.perf_counter()
        try:
            # Authentication before anything reads the body: 401, never a 422 that would tell
            # an anonymous caller about the document's shape.
            scope = scope_of(request.headers.get("authorization"))
            needed = "write" if request.method in _MUTATING else "read"
            if request.url.path.startswith("/v1/") and not (scope == "write" or scope == needed):
                response: Response = unauthorized()
            else:
                try:
                    response = await call_next(request)
                except Exception:  # no handler took it: a 500 that is logged and counted
                    log.exception("unhandled error in %s %s", request.method, request.url.path)
                    response = JSONResponse({"detail": "internal error"}, status_code=500)
            route_path = getattr(request.scope.get("route"), "path", "unmatched")
            metrics.requests.labels(request.method, route_path, str(response.status_code)).inc()
            response.headers["X-Request-ID"] = rid
            log.info(  # inside the context, so the access line carries the request id
                "%s %s", request.method, request.url.path,
                extra={"path": route_path, "code": response.status_code,
                       "duration_ms": round(1000 * (time.perf_counter() - started), 2)},
            )  # fmt: skip
        finally:
            request_id_var.reset(token)
        return response

    return middleware


class BodySizeLimit:
    """ASGI middleware: 413 for bodies over ``limit`` bytes, 408 for one not in by ``timeout_s``.

    A client that trickles its body (a byte every few seconds) held a connection and a request
    slot for as long as it liked; the whole body must now arrive within ``timeout_s`` of the
    request's start.
    """

    def __init__(self, app: ASGIApp, limit: int, timeout_s: float = 30.0) -> None:
        self.app, self.limit, self.timeout_s = app, limit, timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Count the body as it arrives and refuse it past the limit or the deadline."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers", [])).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            await self._refuse(send, 413, f"larger than {self.limit} bytes, expected at most that")
            return
        seen = 0
        complete = False
        deadline = time.monotonic() + self.timeout_s

        async def counted() -> Message:
            nonlocal seen, complete
            if complete:  # after the body: a wait for the disconnect, no deadline
                return await receive()
            try:
                message = await asyncio.wait_for(receive(), max(deadline - time.monotonic(), 0))
            except TimeoutError:
                raise _TooSlowError from None
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                complete = not message.get("more_body", False)
                if seen > self.limit:
                    raise _TooLargeError
            return message

        try:
            await self.app(scope, counted, send)
        except _TooLargeError:
            await self._refuse(send, 413, f"larger than {self.limit} bytes, expected at most that")
        except _TooSlowError:
            await self._refuse(send, 408, f"not received within {self.timeout_s:g} s")

    async def _refuse(self, send: Send, status: int, why: str) -> None:
        body = json.dumps({"detail": f"request body: {why}"}).encode()
        await send({"type": "http.response.start", "status": status,
                    "headers": [(b"content-type", b"application/json")]})  # fmt: skip
        await send({"type": "http.response.body", "body": body})


class _TooSlowError(Exception):
    pass


class _TooLargeError(Exception):
    pass
