"""Plan -> mission items -> vehicle: the one upload routine the CLI and the API share."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from planner.document import PlanDocument
from service.mavlink.conversion import (
    ConversionOptions,
    MissionConversion,
    convert_plan,
    require_flyable,
)
from service.mavlink.envelope import read_envelope
from service.mavlink.geofence import MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY
from service.mavlink.items import MissionItem, Profile, profile_of_autopilot
from service.mavlink.link import MavlinkError, MavlinkLink
from service.mavlink.protocol import (
    MissionClient,
    MissionProtocolError,
    MissionTimeoutError,
    ProtocolTimeouts,
    TransferProgress,
    VerificationError,
    verify,
)
from service.mavlink.speeds import STILL_AIR, read_wind
from service.mavlink.vehicle_state import VehicleState

#: The transfers of one upload, in the order they happen: the vehicle's mission read first (to
#: restore it on failure), the new one sent, read back, then the fence and rally points, each
#: sent and read back.
UploadStage = Literal[
    "backup", "mission", "verify", "fence", "fence verify", "rally", "rally verify"
]
#: Called with (stage, items done, items in the stage's transfer) as an upload goes.
UploadProgress = Callable[[UploadStage, int, int], None]


class ThrottledProgress:
    """An :data:`UploadProgress` that passes on a few calls: each stage's first and last.

    In between at most one call per ``interval_s``: for listeners that store or send every
    call (a 700-item mission sent and read back is 1400 calls in 2 s on loopback).
    """

    def __init__(self, progress: UploadProgress, interval_s: float = 0.2) -> None:
        self.progress, self.interval_s = progress, interval_s
        self._stage: UploadStage | None = None
        self._at_s = -float("inf")

    def __call__(self, stage: UploadStage, done: int, total: int) -> None:
        """Pass the call on if it starts or ends a stage, or ``interval_s`` has passed."""
        now = time.monotonic()
        if stage != self._stage or done >= total or now - self._at_s >= self.interval_s:
            self._stage, self._at_s = stage, now
            self.progress(stage, done, total)


def _staged(progress: UploadProgress | None, stage: UploadStage) -> TransferProgress | None:
    """Return the transfer callback that reports ``stage`` to ``progress`` (None for none)."""
    if progress is None:
        return None
    return lambda done, total: progress(stage, done, total)


class ProfileMismatchError(MavlinkError):
    """The vehicle's HEARTBEAT names another autopilot than the profile the mission was made for."""

    def __init__(self, profile: Profile, detected: Profile, autopilot: int) -> None:
        super().__init__(
            f"profile: got {profile!r}, but the vehicle's HEARTBEAT says autopilot {autopilot} "
            f"({detected!r}); expected profile {detected!r} for this vehicle"
        )
        self.profile, self.detected = profile, detected


class MissionActiveError(MavlinkError):
    """An upload with ``start`` to a vehicle already flying a mission, without ``restart``."""

    def __init__(self, mode: str) -> None:
        super().__init__(
            f"start: the vehicle is armed and flying its mission (mode {mode}); starting would "
            "send it back to the first item. Upload without start to change the mission in "
            "flight, or ask for restart to start it over"
        )
        self.mode = mode


@dataclass(frozen=True)
class UploadRequest:
    """Where and how to upload.

    Attributes
    ----------
    connection
        pymavlink connection string of the vehicle.
    profile, tolerance_m
        Conversion options.
    verify
        Read the mission back and compare.
    start
        Set the first item current and send MAV_CMD_MISSION_START (only when asked). Refused,
        before anything is sent, when the vehicle is already armed in its mission mode, unless
        ``restart`` is set too.
    restart
        Let ``start`` restart a mission the vehicle is flying.
    arm
        After the start, arm the vehicle (retrying while its pre-arm checks refuse): what a
        mission that takes off needs. Never done unless asked.
    geofence
        Upload the exclusion circles (FENCE) and the rally point (RALLY) too
        (:mod:`service.mavlink.geofence`), verified like the mission when ``verify`` is set.
    wind
        Command airspeeds for the wind the vehicle reports (else for still air).
    key
        MAVLink 2 signing key (32 bytes) or None.
    check_envelope
        Read the vehicle's airspeed and roll limits first and refuse a plan outside them
        (:mod:`service.mavlink.envelope`).
    heartbeat_timeout_s
        How long to wait for the vehicle's heartbeat.
    restore_on_failure
        Read the mission the vehicle holds before uploading; if the new one then fails to
        verify, or the transfer times out while the vehicle is still heard, upload the old one
        back (and verify it). A rejected upload needs nothing: the vehicle keeps its mission.
    """

    connection: str
    profile: Profile = "ardupilot"
    tolerance_m: float = 100.0
    verify: bool = True
    start: bool = False
    restart: bool = False
    arm: bool = False
    geofence: bool = True
    wind: bool = True
    key: bytes | None = None
    heartbeat_timeout_s: float = 10.0
    #: Read the vehicle's mission first, and put it back if the new one fails after replacing it.
    restore_on_failure: bool = True
    #: Read the vehicle's limits and refuse a plan outside them before anything is uploaded.
    check_envelope: bool = True
    timeouts: ProtocolTimeouts = field(default_factory=ProtocolTimeouts)


@dataclass
class UploadOutcome:
    """What happened, for the log, the API and the CLI."""

    items: int
    vehicle_system: int
    vehicle_component: int
    upload_s: float
    resends: int
    verified: bool
    started: bool
    conversion: MissionConversion
    armed: bool = False
    fence_items: int = 0
    rally_items: int = 0

    def to_json(self) -> dict[str, Any]:
        """Return a JSON-able summary."""
        wp, tr = self.conversion.waypoint_metrics, self.conversion.track_metrics
        return {
            "items": self.items,
            "vehicle": {"system": self.vehicle_system, "component": self.vehicle_component},
            "upload_s": self.upload_s,
            "resends": self.resends,
            "verified": self.verified,
            "started": self.started,
            "armed": self.armed,
            "fence_items": self.fence_items,
            "rally_items": self.rally_items,
            "speed_commands": self.conversion.speed_notes(),
            "max_deviation_m": self.conversion.max_deviation_m,
            "waypoint_detection_probability": wp.detection_probability,
            "waypoint_expected_detections": wp.expected_detections,
            "track_detection_probability": tr.detection_probability,
            "track_expected_detections": tr.expected_detections,
        }


def restore_mission(client: MissionClient, previous: list[MissionItem], profile: Profile) -> str:
    """Upload the mission the vehicle held before, verified; return what happened, for the error."""
    if client.link.silent_for_s() >= client.timeouts.reply_s:
        return "the vehicle is silent: its mission is unknown, read it back before flying"
    try:
        client.upload(previous)
        verify(client, previous, profile)
    except MavlinkError as exc:
        return f"restoring its previous mission ({len(previous)} items) failed too: {exc}"
    return f"the vehicle's previous mission ({len(previous)} items) was restored"


def upload_plan(
    plan: PlanDocument, request: UploadRequest, progress: UploadProgress | None = None
) -> UploadOutcome:
    """Convert ``plan`` for ``request.profile`` and upload it; verify and start if asked.

    ``progress`` hears every item of every transfer, with its :data:`UploadStage`.

    Raises
    ------
    service.mavlink.link.MavlinkError
        Typed: timeouts, rejections (the vehicle keeps its previous mission), verification,
        and before anything is sent: :class:`ProfileMismatchError` for a vehicle whose HEARTBEAT
        names another autopilot, :class:`service.mavlink.envelope.EnvelopeError` for a plan
        outside its limits.
    service.mavlink.conversion.ConversionError
        For a plan that must not be flown.
    """
    require_flyable(plan)
    with MavlinkLink(request.connection, key=request.key) as link:
        heartbeat = link.wait_heartbeat(request.heartbeat_timeout_s)
        detected = profile_of_autopilot(heartbeat.autopilot)
        if detected is not None and detected != request.profile:
            raise ProfileMismatchError(request.profile, detected, int(heartbeat.autopilot))
        state = VehicleState().updated(heartbeat)
        if request.start and not request.restart and state.flying_mission:
            raise MissionActiveError(state.mode or "?")
        wind = read_wind(link, request.profile) if request.wind else STILL_AIR
        conversion = convert_plan(
            plan,
            ConversionOptions(profile=request.profile, tolerance_m=request.tolerance_m, wind=wind),
        )
        if request.check_envelope:
            airspeeds = [c.airspeed_m_s for c in conversion.speed_commands]
            read_envelope(link, request.profile).check(plan, airspeeds)
        client = MissionClient(link, request.timeouts)
        previous = (
            client.download(_staged(progress, "backup")) if request.restore_on_failure else None
        )
        t0 = time.monotonic()
        try:
            report = client.upload(conversion.items, _staged(progress, "mission"))
            upload_s = time.monotonic() - t0
            if request.verify:
                verify(client, conversion.items, request.profile, _staged(progress, "verify"))
        except (VerificationError, MissionTimeoutError, MissionProtocolError) as exc:
            if previous is None:
                raise
            raise type(exc)(f"{exc}; {restore_mission(client, previous, request.profile)}") from exc
        fence: list[MissionItem] = []
        rally: list[MissionItem] = []
        if request.geofence and conversion.geofence is not None:
            fence, rally = conversion.geofence.fence_items, conversion.geofence.rally_items
            transfers: list[tuple[int, list[MissionItem], UploadStage, UploadStage]] = [
                (MAV_MISSION_TYPE_FENCE, fence, "fence", "fence verify"),
                (MAV_MISSION_TYPE_RALLY, rally, "rally", "rally verify"),
            ]
            for mission_type, items, stage, check in transfers:
                other = MissionClient(link, request.timeouts, mission_type=mission_type)
                other.upload(items, _staged(progress, stage))
                if request.verify:
                    verify(other, items, request.profile, _staged(progress, check))
        if request.start:
            first = 1 if request.profile == "ardupilot" else 0
            client.set_current(first)
            client.start()
        if request.arm:
            client.arm()
        return UploadOutcome(
            items=len(conversion.items),
            vehicle_system=link.target_system,
            vehicle_component=link.target_component,
            upload_s=upload_s,
            resends=report.resends,
            verified=request.verify,
            started=request.start,
            conversion=conversion,
            armed=request.arm,
            fence_items=len(fence),
            rally_items=len(rally),
        )
