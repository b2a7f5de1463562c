"""Live missions: a plan flown by a vehicle the service follows and re-plans as threats change."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Depends, Header, HTTPException, Response
from fastapi.sse import EventSourceResponse, ServerSentEvent

from planner.document import PlanDocument
from planner.updates import MissionUpdate
from service.api.deps import (
    Authorized,
    LiveDep,
    Readable,
    SettingsDep,
    StoreDep,
    UploadsDep,
    with_allowed_connection,
)
from service.api.schemas import LiveMissionIn, LiveMissionView, MapView, UpdateAccepted
from service.api.strict_json import StrictJSONRoute
from service.live.manager import LiveMissionError
from service.live.runner import LiveRequest
from service.store import LiveMissionRecord

router = APIRouter(
    prefix="/v1/missions", tags=["live missions"], route_class=StrictJSONRoute,
    dependencies=Readable,
)  # fmt: skip
#: How often an event stream looks for new events (s).
EVENT_POLL_S = 0.1


def _allowed(body: LiveMissionIn, settings: SettingsDep) -> LiveMissionIn:
    """Return the request, if its connection is on the allowlist (checked before anything else)."""
    return with_allowed_connection(body, settings)


def _http(exc: LiveMissionError) -> HTTPException:
    return HTTPException(exc.status, str(exc))


def mission_or_404(mission_id: str, store: StoreDep) -> LiveMissionRecord:
    """Return the live mission ``mission_id``, or 404."""
    mission = store.get_live_mission(mission_id)
    if mission is None:
        raise HTTPException(404, f"mission_id: no live mission {mission_id!r}")
    return mission


MissionDep = Annotated[LiveMissionRecord, Depends(mission_or_404)]


@router.post(
    "", status_code=202, response_model=LiveMissionView, dependencies=Authorized,
    responses={
        403: {"description": "connection not on the allowlist"},
        404: {"description": "no such plan"},
        409: {"description": "the plan has not succeeded, or the vehicle is busy"},
    },
)  # fmt: skip
def create_live_mission(
    body: Annotated[LiveMissionIn, Depends(_allowed)],
    response: Response,
    settings: SettingsDep,
    store: StoreDep,
    uploads: UploadsDep,
    live: LiveDep,
) -> LiveMissionView:
    """Upload, verify and start a succeeded plan on a vehicle, then follow and re-plan it."""
    job = store.get_job(body.plan_id)
    if job is None:
        raise HTTPException(404, f"plan_id: no plan {body.plan_id!r}")
    if job.status != "succeeded" or job.result is None:
        raise HTTPException(409, f"plan_id: plan {job.id} is {job.status!r}, expected 'succeeded'")
    busy = uploads.active_upload(body.connection)
    if busy is not None:
        raise HTTPException(409, f"connection: upload {busy!r} to this vehicle is in progress")
    request = LiveRequest(
        body.connection, body.profile, body.tolerance_m, body.lead_floor_s,
        settings.upload_heartbeat_timeout_s, settings.signing_key(body.connection),
    )  # fmt: skip
    try:
        mission = live.start(job.id, PlanDocument.model_validate(job.result), request)
    except LiveMissionError as exc:
        raise _http(exc) from exc
    response.headers["Location"] = f"/v1/missions/{mission.id}"
    return LiveMissionView.of(mission, [], with_plan=False)


@router.get("", response_model=list[LiveMissionView])
def list_live_missions(store: StoreDep, status: str | None = None) -> list[LiveMissionView]:
    """List the live missions (those being followed, or with ``status`` those in that state)."""
    statuses = (status,) if status else ("starting", "flying", "reconnecting")
    return [
        LiveMissionView.of(m, store.live_updates_of(m.id), with_plan=False)
        for m in store.live_missions_with_status(*statuses)
    ]


@router.get("/{mission_id}", response_model=LiveMissionView)
def get_live_mission(
    mission: MissionDep, store: StoreDep, live: LiveDep, include_plan: bool = False
) -> LiveMissionView:
    """Return the mission's state, every update with its re-plan, and (asked) the plan in force."""
    # The updates first, then the mission again: a runner writes a splice's mission before its
    # record, so a record read here comes with the mission it made.
    updates = store.live_updates_of(mission.id)
    mission = store.get_live_mission(mission.id) or mission
    return LiveMissionView.of(mission, updates, include_plan, live.state_of(mission.id))


@router.get("/{mission_id}/map", response_model=MapView)
def get_live_mission_map(mission: MissionDep) -> MapView:
    """Return the plan in force for the operator's map (as ``GET /v1/plans/{id}/map``)."""
    return MapView.of(mission.job_id, PlanDocument.model_validate(mission.plan))


@router.get("/{mission_id}/events", response_class=EventSourceResponse)
async def live_mission_events(
    mission: MissionDep,
    live: LiveDep,
    last_event_id: Annotated[int | None, Header(ge=0)] = None,
) -> AsyncIterator[ServerSentEvent]:
    """Stream the mission's events (server-sent events).

    ``state`` at 2 Hz, ``upload_progress``, ``upload``, ``replan``, ``rehearsal`` (the timed
    dry run of a re-plan that sets the first handover lead), ``update``, ``status``,
    ``warning``. A client that reconnects
    with ``Last-Event-ID`` gets what it missed (the last 2000 events are kept). A mission this
    process does not follow sends its stored state and status, then ends.
    """
    log = live.events(mission.id)
    if log is None:
        yield ServerSentEvent(data=mission.state, event="state")
        yield ServerSentEvent(data={"status": mission.status, "error": mission.error},
                              event="status")  # fmt: skip
        return
    seen = last_event_id or 0
    while True:
        closed = log.closed  # read before the events: nothing published before it is missed
        for event in log.after(seen):
            yield ServerSentEvent(data=event.data, event=event.kind, id=str(event.id))
            seen = event.id
        if closed:
            return
        await asyncio.sleep(EVENT_POLL_S)


@router.post(
    "/{mission_id}/updates", status_code=202, response_model=UpdateAccepted,
    dependencies=Authorized,
    responses={
        404: {"description": "no such live mission"},
        409: {"description": "the mission is not followed now"},
        422: {"description": "an update that cannot apply (the field named)"},
    },
)  # fmt: skip
def post_update(
    mission_id: str, update: MissionUpdate, response: Response, live: LiveDep
) -> UpdateAccepted:
    """Add, move or remove radars, move or remove waypoints ahead: recorded, then re-planned."""
    try:
        update_id = live.post_update(mission_id, update)
    except LiveMissionError as exc:
        raise _http(exc) from exc
    location = f"/v1/missions/{mission_id}"
    response.headers["Location"] = location
    return UpdateAccepted(id=update_id, mission_id=mission_id, status="queued", location=location)


@router.delete("/{mission_id}", response_model=LiveMissionView, dependencies=Authorized)
def stop_live_mission(mission: MissionDep, store: StoreDep, live: LiveDep) -> LiveMissionView:
    """Stop following the mission; the vehicle keeps flying the mission it holds."""
    try:
        record = live.stop(mission.id)
    except LiveMissionError as exc:
        raise _http(exc) from exc
    return LiveMissionView.of(record, store.live_updates_of(record.id), with_plan=False)
