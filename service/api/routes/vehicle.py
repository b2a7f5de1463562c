"""A vehicle on the allowlist, by its connection: its mission, its current item, its state.

The same verbs as ``lowobs mission download|clear|set-current|watch``
(:mod:`service.mavlink.vehicle`). Each is one short MAVLink exchange, answered when it is done
(FastAPI runs these ``def`` endpoints in its thread pool). A vehicle that does not answer is
504, one that refuses is 502, both with the typed error's message.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, HTTPException, Response

from service.api.deps import (
    AllowedConnection,
    Authorized,
    Readable,
    SettingsDep,
    with_allowed_connection,
)
from service.api.schemas import CurrentItemIn, CurrentItemView, VehicleMissionView
from service.api.strict_json import StrictJSONRoute
from service.mavlink.files import to_wpl
from service.mavlink.link import LinkTimeoutError, MavlinkError
from service.mavlink.protocol import MissionTimeoutError
from service.mavlink.vehicle import (
    MISSION_TYPES,
    ItemOutOfRangeError,
    VehicleTarget,
    clear_mission,
    download_mission,
    set_current_item,
    vehicle_state,
)

router = APIRouter(
    prefix="/v1/vehicle", tags=["vehicle"], route_class=StrictJSONRoute, dependencies=Readable
)
MissionType = Literal["mission", "fence", "rally"]
_ERRORS: dict[int | str, dict[str, Any]] = {
    502: {"description": "the vehicle refused or answered out of protocol"},
    504: {"description": "the vehicle did not answer"},
    403: {"description": "connection not on the allowlist"},
}


def _target(connection: str, settings: SettingsDep) -> VehicleTarget:
    return VehicleTarget(
        connection,
        key=settings.signing_key(connection),
        heartbeat_timeout_s=settings.upload_heartbeat_timeout_s,
    )


@router.get("/connections")
def list_connections(settings: SettingsDep) -> list[str]:
    """List the connections on the upload allowlist (the vehicles uploads may target)."""
    return list(settings.upload_allowlist)


@contextmanager
def _answered() -> Iterator[None]:
    """Turn the vehicle's typed errors into HTTP ones, with their messages."""
    try:
        yield
    except ItemOutOfRangeError as exc:
        raise HTTPException(422, str(exc)) from exc
    except (LinkTimeoutError, MissionTimeoutError) as exc:
        raise HTTPException(504, f"{type(exc).__name__}: {exc}") from exc
    except MavlinkError as exc:
        raise HTTPException(502, f"{type(exc).__name__}: {exc}") from exc
    except OSError as exc:
        raise HTTPException(502, f"connection: cannot open it: {exc}") from exc


@router.get("/mission", response_model=VehicleMissionView, responses=_ERRORS)
def get_vehicle_mission(
    connection: AllowedConnection,
    settings: SettingsDep,
    mission_type: MissionType = "mission",
    format: Literal["json", "wpl"] = "json",
) -> VehicleMissionView | Response:
    """Read back the items the vehicle holds (mission, fence or rally), as JSON or QGC WPL 110."""
    with _answered():
        items = download_mission(_target(connection, settings), MISSION_TYPES[mission_type])
    if format == "wpl":
        return Response(
            to_wpl(items),
            media_type="text/plain",
            headers={"Content-Disposition": 'attachment; filename="vehicle.waypoints"'},
        )
    return VehicleMissionView(
        connection=connection, mission_type=mission_type, items=[i.__dict__ for i in items]
    )


@router.delete("/mission", status_code=204, dependencies=Authorized, responses=_ERRORS)
def delete_vehicle_mission(
    connection: AllowedConnection, settings: SettingsDep, mission_type: MissionType = "mission"
) -> Response:
    """Clear the vehicle's mission (or its fence or rally points)."""
    with _answered():
        clear_mission(_target(connection, settings), MISSION_TYPES[mission_type])
    return Response(status_code=204)


def _allowed_body(body: CurrentItemIn, settings: SettingsDep) -> CurrentItemIn:
    return with_allowed_connection(body, settings)


@router.put(
    "/mission/current", response_model=CurrentItemView, dependencies=Authorized,
    responses={**_ERRORS, 422: {"description": "seq is not an item of the vehicle's mission"}},
)  # fmt: skip
def put_current_item(
    body: Annotated[CurrentItemIn, Depends(_allowed_body)], settings: SettingsDep
) -> CurrentItemView:
    """Make item ``seq`` the vehicle's current one (refused if its mission has no such item)."""
    with _answered():
        count = set_current_item(_target(body.connection, settings), body.seq)
    return CurrentItemView(connection=body.connection, seq=body.seq, mission_count=count)


@router.get("/state", responses=_ERRORS)
def get_vehicle_state(connection: AllowedConnection, settings: SettingsDep) -> dict[str, object]:
    """Mode, armed, position, speeds and current item after listening for 1.5 s."""
    with _answered():
        return vehicle_state(_target(connection, settings)).to_json()
