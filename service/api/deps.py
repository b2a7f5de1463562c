"""The API's dependencies, as ``Annotated`` types: settings, store, pools, the token, a job."""

from __future__ import annotations

import secrets
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Protocol, Self, TypeVar

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import SecretStr

from planner.document import PlanDocument
from service.api.observability import Metrics
from service.batches import BatchQueue
from service.job_watch import JobWatch
from service.jobs import PlanningPool
from service.live.manager import LiveMissions
from service.mavlink.connection import Connection, ConnectionStringError, shown
from service.settings import Settings
from service.store import BatchRecord, JobRecord, Store
from service.upload_jobs import UploadQueue

TokenScope = Literal["write", "read"]


def _matches(given: str, secret: SecretStr | None) -> bool:
    expected = secret.get_secret_value() if secret else ""
    return bool(expected) and secrets.compare_digest(given.encode(), expected.encode())


def token_scope(settings: Settings, authorization: str | None) -> TokenScope | None:
    """Return what a bearer token grants: "write" (which reads too), "read", or None.

    Compared with :func:`secrets.compare_digest` (time independent of where the strings differ);
    with no token configured nothing passes.
    """
    scheme, _, given = (authorization or "").partition(" ")
    if scheme.lower() != "bearer":
        return None
    given = given.strip()
    if _matches(given, settings.api_token):
        return "write"
    if _matches(given, settings.read_token):
        return "read"
    return None


def token_ok(settings: Settings, authorization: str | None) -> bool:
    """Whether an Authorization header carries the service's (write) bearer token."""
    return token_scope(settings, authorization) == "write"


@dataclass(frozen=True)
class ServiceState:
    """What the app's endpoints share (``app.state.lowobs``)."""

    settings: Settings
    store: Store
    pool: PlanningPool
    uploads: UploadQueue
    metrics: Metrics
    live: LiveMissions
    watch: JobWatch
    batches: BatchQueue


async def _state(request: Request) -> ServiceState:
    # async: trivial dependencies stay on the event loop (a sync one costs a thread hop; five of
    # them per request took POST /v1/plans from 147 to 251 ms p50 under 50 concurrent POSTs).
    state: ServiceState = request.app.state.lowobs
    return state


StateDep = Annotated[ServiceState, Depends(_state)]


def _part(name: str) -> Callable[[ServiceState], Any]:
    """Return a dependency that hands one part of the shared state to an endpoint."""

    async def part(state: StateDep) -> Any:
        return getattr(state, name)

    return part


SettingsDep = Annotated[Settings, Depends(_part("settings"))]
StoreDep = Annotated[Store, Depends(_part("store"))]
PoolDep = Annotated[PlanningPool, Depends(_part("pool"))]
UploadsDep = Annotated[UploadQueue, Depends(_part("uploads"))]
MetricsDep = Annotated[Metrics, Depends(_part("metrics"))]
LiveDep = Annotated[LiveMissions, Depends(_part("live"))]
WatchDep = Annotated[JobWatch, Depends(_part("watch"))]
BatchesDep = Annotated[BatchQueue, Depends(_part("batches"))]

_bearer = HTTPBearer(auto_error=False)


async def require_token(
    settings: SettingsDep,
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """Dependency of the mutating endpoints (also declares the scheme in OpenAPI).

    The request-context middleware has already refused a request without the token before its
    body was read; this keeps the rule stated at the route too.
    """
    if not token_ok(settings, request.headers.get("authorization")):
        raise HTTPException(
            401, "Authorization: a valid bearer token is required",
            headers={"WWW-Authenticate": "Bearer"},
        )  # fmt: skip


Authorized = [Depends(require_token)]


async def require_read_token(
    settings: SettingsDep,
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """Dependency of every ``/v1`` router: a read or the write token (declared in OpenAPI too)."""
    if token_scope(settings, request.headers.get("authorization")) is None:
        raise HTTPException(
            401, "Authorization: a valid bearer token is required",
            headers={"WWW-Authenticate": "Bearer"},
        )  # fmt: skip


#: Router-level: everything under /v1 needs a token (writes add :data:`Authorized`).
Readable = [Depends(require_read_token)]


def require_allowed(connection: str, settings: Settings) -> str:
    """Return ``connection``'s normal form if it is on the operator's allowlist, else 403.

    Compared in the normal form (:class:`service.mavlink.connection.Connection`), so that
    ``udp:`` and ``udpin:``, or a device and a link to it, are one entry; a string lowobs would
    not open is 422. Only the vehicles the operator listed are ever contacted: a request cannot
    make the service send MAVLink to an address of its choosing.
    """
    try:
        normal = str(Connection.parse(connection))
    except ConnectionStringError as exc:
        raise HTTPException(422, str(exc)) from exc
    if normal not in settings.upload_allowlist:
        raise HTTPException(
            403, f"connection: {shown(connection)} is not on LOWOBS_UPLOAD_ALLOWLIST"
        )
    return normal


class _HasConnection(Protocol):
    connection: str

    def model_copy(self, *, update: dict[str, Any]) -> Self: ...


_Body = TypeVar("_Body", bound=_HasConnection)


def with_allowed_connection(body: _Body, settings: Settings) -> _Body:
    """Return ``body`` with its ``connection`` in normal form, if on the allowlist (else 403).

    What a request body naming a vehicle goes through first, before anything is looked up.
    """
    return body.model_copy(update={"connection": require_allowed(body.connection, settings)})


async def _allowed_query(connection: str, settings: SettingsDep) -> str:
    return require_allowed(connection, settings)


#: A ``?connection=`` query parameter that is on the allowlist.
AllowedConnection = Annotated[str, Depends(_allowed_query)]


def batch_or_404(batch_id: str, store: StoreDep) -> BatchRecord:
    """Return the batch ``batch_id``, or 404."""
    batch = store.get_batch(batch_id)
    if batch is None:
        raise HTTPException(404, f"batch_id: no batch {batch_id!r}")
    return batch


BatchDep = Annotated[BatchRecord, Depends(batch_or_404)]


def job_or_404(plan_id: str, store: StoreDep) -> JobRecord:
    """Return the job ``plan_id``, or 404."""
    job = store.get_job(plan_id)
    if job is None:
        raise HTTPException(404, f"plan_id: no plan {plan_id!r}")
    return job


JobDep = Annotated[JobRecord, Depends(job_or_404)]


def succeeded_plan(job: JobDep) -> PlanDocument:
    """Return the plan document of a succeeded job, or 409."""
    if job.status != "succeeded" or job.result is None:
        raise HTTPException(409, f"plan {job.id}: status is {job.status!r}, expected 'succeeded'")
    return PlanDocument.model_validate(job.result)


PlanDep = Annotated[PlanDocument, Depends(succeeded_plan)]
