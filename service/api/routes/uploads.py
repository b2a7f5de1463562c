"""Uploads of a plan's mission to vehicles on the operator's allowlist, and their history."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Response

from service.api.deps import (
    Authorized,
    JobDep,
    LiveDep,
    PlanDep,
    SettingsDep,
    StoreDep,
    UploadsDep,
    with_allowed_connection,
)
from service.api.schemas import UploadIn, UploadView
from service.api.strict_json import StrictJSONRoute
from service.mavlink.upload import UploadRequest
from service.upload_jobs import VehicleBusyError

router = APIRouter(
    prefix="/v1/plans/{plan_id}/uploads", tags=["uploads"], route_class=StrictJSONRoute
)


def _allowed(body: UploadIn, settings: SettingsDep) -> UploadIn:
    """Return the upload, if its connection is on the allowlist (checked before anything else)."""
    return with_allowed_connection(body, settings)


@router.post(
    "", status_code=202, response_model=UploadView, dependencies=Authorized,
    responses={
        403: {"description": "connection not on the allowlist"},
        409: {"description": "an upload to this vehicle is in progress (its id in the detail)"},
    },
)  # fmt: skip
def create_upload(
    # Dependencies are solved in order: the allowlist before the plan is even looked up.
    body: Annotated[UploadIn, Depends(_allowed)],
    plan: PlanDep,
    plan_id: str,
    response: Response,
    settings: SettingsDep,
    store: StoreDep,
    uploads: UploadsDep,
    live: LiveDep,
) -> UploadView:
    """Upload the plan's mission to a vehicle on the allowlist (a job; poll its status)."""
    following = live.active_on(body.connection)
    if following is not None:
        raise HTTPException(
            409, f"connection: live mission {following!r} follows this vehicle; stop it first",
            headers={"Location": f"/v1/missions/{following}"},
        )  # fmt: skip
    request = UploadRequest(
        body.connection, body.profile, body.tolerance_m, body.verify, body.start,
        heartbeat_timeout_s=settings.upload_heartbeat_timeout_s,
        key=settings.signing_key(body.connection),
        check_envelope=body.check_envelope, arm=body.arm, geofence=body.geofence, wind=body.wind,
        restore_on_failure=body.restore_on_failure, restart=body.restart,
    )  # fmt: skip
    try:
        upload = uploads.submit(plan_id, plan, request)
    except VehicleBusyError as exc:
        running = store.get_upload(exc.upload_id)
        where = f"/v1/plans/{running.job_id}/uploads/{running.id}" if running else ""
        raise HTTPException(409, str(exc), headers={"Location": where}) from exc
    response.headers["Location"] = f"/v1/plans/{plan_id}/uploads/{upload.id}"
    return UploadView.of(upload)


@router.get("", response_model=list[UploadView])
def list_uploads(job: JobDep, store: StoreDep) -> list[UploadView]:
    """List every upload of a plan: what went to which vehicle, when, with what outcome."""
    return [UploadView.of(u) for u in store.uploads_of(job.id)]


@router.get("/{upload_id}", response_model=UploadView)
def get_upload(plan_id: str, upload_id: str, store: StoreDep) -> UploadView:
    """Return one upload's status and outcome."""
    upload = store.get_upload(upload_id)
    if upload is None or upload.job_id != plan_id:
        raise HTTPException(404, f"upload_id: no upload {upload_id!r} of plan {plan_id!r}")
    return UploadView.of(upload)
