"""What the API's requests and answers look like (the plan itself is ``planner.PlanDocument``)."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import Field

from planner.arrays import FloatArray
from planner.crossings import ZoneCrossing, zone_crossings
from planner.document import PlanDocument
from planner.evaluation import FlightMetrics, detection_profile
from planner.scenario import Scenario, StrictModel
from planner.study import Variations
from service.mavlink.conversion import MissionConversion
from service.mavlink.items import Profile
from service.mavlink.upload import UploadStage
from service.store import (
    BatchRecord,
    BatchStatus,
    JobRecord,
    JobStatus,
    LiveMissionRecord,
    LiveStatus,
    LiveUpdateRecord,
    UploadRecord,
)


class JobCreated(StrictModel):
    """The answer to POST /v1/plans."""

    id: str
    status: str
    location: str


class JobView(StrictModel):
    """A planning job: status, progress, and when done its plan document."""

    id: str
    status: JobStatus
    created_at: float
    started_at: float | None
    finished_at: float | None
    attempts: int
    progress: dict[str, Any]
    error: str | None
    #: The service replica running the job, or that ran it last (None before it started).
    replica: str | None = None
    #: A cancel was asked of a replica other than the one running the job; it stops it shortly.
    cancel_requested: bool = False
    result: PlanDocument | None = None

    @classmethod
    def of(cls, job: JobRecord, with_result: bool = True) -> JobView:
        """Return the view of a stored job (its result only when asked for)."""
        return cls(
            id=job.id, status=job.status, created_at=job.created_at, started_at=job.started_at,
            finished_at=job.finished_at, attempts=job.attempts, progress=job.progress,
            error=job.error, replica=job.owner, cancel_requested=job.cancel_requested,
            result=PlanDocument.model_validate(job.result) if with_result and job.result else None,
        )  # fmt: skip


class UploadIn(StrictModel):
    """What to upload where."""

    connection: Annotated[str, Field(examples=["udpout:127.0.0.1:14550"])]
    profile: Profile = "ardupilot"
    verify: bool = True
    start: bool = False
    #: With start: restart the mission of a vehicle already flying one (refused otherwise).
    restart: bool = False
    tolerance_m: Annotated[float, Field(gt=0, le=10_000)] = 100.0
    #: Refuse a plan outside the vehicle's airspeed and roll limits (read from it first).
    check_envelope: bool = True
    #: Arm the vehicle after the start (a mission that takes off needs it; never by default).
    arm: bool = False
    #: Upload the exclusion circles (FENCE) and rally point (RALLY) with the mission.
    geofence: bool = True
    #: Command airspeeds for the wind the vehicle reports (else for still air).
    wind: bool = True
    #: Read the vehicle's mission first and put it back if the new one fails after replacing it.
    restore_on_failure: bool = True


class UploadProgressView(StrictModel):
    """How far the transfer under way has come (items of this stage's transfer)."""

    stage: UploadStage
    done: int
    total: int


class UploadView(StrictModel):
    """An upload: request, status, progress and outcome."""

    id: str
    job_id: str
    status: Literal["queued", "running", "succeeded", "failed"]
    request: dict[str, Any]
    created_at: float
    finished_at: float | None
    outcome: dict[str, Any] | None
    error: str | None
    #: The last transfer heard of (None before the first item): each of the mission, its
    #: read-back, fence and rally, counted in items.
    progress: UploadProgressView | None
    #: The service replica sending it.
    replica: str | None = None

    @classmethod
    def of(cls, upload: UploadRecord) -> UploadView:
        """Return the view of a stored upload."""
        fields = {**upload.__dict__, "progress": upload.progress or None}
        fields["replica"] = fields.pop("owner")
        return cls(**fields)


class MissionView(StrictModel):
    """A plan's mission items for one profile, with how the waypoint route scores."""

    profile: Profile
    tolerance_m: float
    max_deviation_m: float
    items: list[dict[str, Any]]
    waypoint_metrics: FlightMetrics
    track_metrics: FlightMetrics

    @classmethod
    def of(cls, conversion: MissionConversion) -> MissionView:
        """Return the view of a conversion."""
        return cls(
            profile=conversion.options.profile,
            tolerance_m=conversion.options.tolerance_m,
            max_deviation_m=conversion.max_deviation_m,
            items=[item.__dict__ for item in conversion.items],
            waypoint_metrics=conversion.waypoint_metrics,
            track_metrics=conversion.track_metrics,
        )


class VehicleMissionView(StrictModel):
    """The items a vehicle holds, as it read them back."""

    connection: str
    mission_type: Literal["mission", "fence", "rally"]
    items: list[dict[str, Any]]


class CurrentItemIn(StrictModel):
    """Which item to make current on which vehicle."""

    connection: Annotated[str, Field(examples=["udpout:127.0.0.1:14550"])]
    seq: Annotated[int, Field(ge=0, le=65535)]


class CurrentItemView(StrictModel):
    """The item made current, and how many the vehicle's mission holds."""

    connection: str
    seq: int
    mission_count: int


class ScenarioImportIn(StrictModel):
    """A route file's text, and the scenario that gives its radars, vehicle and solver."""

    format: Literal["plan", "wpl", "kml"]
    text: Annotated[str, Field(min_length=1, description="the .plan, WPL or KML file's text")]
    #: A built-in scenario by name (never a path: the API reads no files of the client's choice).
    base: str = "sitl"
    #: A whole scenario instead of a built-in one.
    base_scenario: Scenario | None = None
    name: Annotated[str, Field(max_length=200)] | None = None
    placemark: Annotated[str, Field(max_length=200)] | None = None


class ScenarioImportView(StrictModel):
    """The scenario flying the imported route, and what the import read and left out."""

    scenario: Scenario
    notes: list[str]


class LiveMissionIn(StrictModel):
    """Which succeeded plan to fly live on which vehicle."""

    plan_id: Annotated[str, Field(min_length=1, max_length=100)]
    connection: Annotated[str, Field(examples=["udpout:127.0.0.1:14550"])]
    profile: Profile = "ardupilot"
    tolerance_m: Annotated[float, Field(gt=0, le=10_000)] = 100.0
    #: The shortest lead of a handover ahead of the vehicle (mission seconds).
    lead_floor_s: Annotated[float, Field(ge=0, le=3600)] = 30.0


class LiveUpdateView(StrictModel):
    """One update of a live mission and what its re-plan came to (``record``, when applied)."""

    id: str
    status: str
    body: dict[str, Any]
    created_at: float
    record: dict[str, Any] | None

    @classmethod
    def of(cls, update: LiveUpdateRecord) -> LiveUpdateView:
        """Return the view of a stored update."""
        return cls(
            id=update.id, status=update.status, body=update.body,
            created_at=update.created_at, record=update.record,
        )  # fmt: skip


class LiveMissionView(StrictModel):
    """A live mission: status, the vehicle's state, every update and its re-plan, the plan."""

    id: str
    job_id: str
    status: LiveStatus
    request: dict[str, Any]
    created_at: float
    finished_at: float | None
    error: str | None
    #: Position, velocity, current item, mission time, the flown exposure so far, link health.
    state: dict[str, Any]
    items_in_force: int | None
    updates: list[LiveUpdateView]
    #: The service replica following the vehicle (its events stream from that one).
    replica: str | None = None
    plan: PlanDocument | None = None

    @classmethod
    def of(
        cls, mission: LiveMissionRecord, updates: list[LiveUpdateRecord], with_plan: bool,
        state: dict[str, Any] | None = None,
    ) -> LiveMissionView:  # fmt: skip
        """Return the view of a stored live mission (the plan in force only when asked for).

        ``state``: the state as of now, for a mission being followed (else the stored one).
        """
        return cls(
            id=mission.id, job_id=mission.job_id, status=mission.status,
            request=mission.request, created_at=mission.created_at,
            finished_at=mission.finished_at, error=mission.error, replica=mission.owner,
            state=mission.state if state is None else state,
            items_in_force=(
                None if mission.in_force is None else len(mission.in_force["items"])
            ),
            updates=[LiveUpdateView.of(u) for u in updates],
            plan=PlanDocument.model_validate(mission.plan) if with_plan else None,
        )  # fmt: skip


class UpdateAccepted(StrictModel):
    """The answer to POST /v1/missions/{id}/updates: the update's id, queued for its re-plan."""

    id: str
    mission_id: str
    status: str
    location: str


class MapLegView(StrictModel):
    """One leg as the operator's map draws it: the 1 s samples, their PND and the leg's figures.

    ``pnd`` is the probability of not being detected at each sample (Eq. 16, every radar, on
    the reference tables), what the track is coloured by. ``from_name``/``to_name`` are the
    route points at the leg's ends (None where a leg ends elsewhere: a loiter's exit point).
    """

    index: int
    status: str
    from_name: str | None
    to_name: str | None
    time_s: float
    length_km: float
    expected_detections: float
    time_in_zones_s: float
    speed_max_ratio: float | None
    speed_min_ratio: float | None
    turn_radius_ratio: float | None
    t_s: list[float]
    north_km: list[float]
    east_km: list[float]
    pnd: list[float]


class MapView(StrictModel):
    """A succeeded plan for the operator's map (local km: the page projects them on WGS84)."""

    plan_id: str
    scenario: Scenario
    legs: list[MapLegView]
    crossings: list[ZoneCrossing]
    expected_detections: float
    straight_line_expected_detections: float
    mission_time_s: float
    path_length_km: float

    @classmethod
    def of(cls, plan_id: str, plan: PlanDocument) -> MapView:
        """Score every leg's samples on the reference tables and find its zone crossings."""
        scenario = plan.scenario
        altitude_km = scenario.vehicle.altitude_km
        legs, crossings = [], []
        for leg in plan.legs:
            samples = leg.track()
            pnd = detection_profile(samples, scenario.radars, altitude_km).pnd
            limits = leg.metrics.limits
            legs.append(
                MapLegView(
                    index=leg.index, status=leg.status,
                    from_name=_route_point_at(scenario, samples.north_km[0], samples.east_km[0]),
                    to_name=_route_point_at(scenario, samples.north_km[-1], samples.east_km[-1]),
                    time_s=leg.metrics.mission_time_s, length_km=leg.metrics.path_length_km,
                    expected_detections=leg.metrics.expected_detections,
                    time_in_zones_s=leg.metrics.time_in_zones_s,
                    speed_max_ratio=limits.speed_max_ratio if limits else None,
                    speed_min_ratio=limits.speed_min_ratio if limits else None,
                    turn_radius_ratio=(
                        limits.turn_radius_ratio
                        if limits and limits.curvature_ratio > 0 else None
                    ),
                    t_s=_rounded(samples.t_s, 2), north_km=_rounded(samples.north_km, 4),
                    east_km=_rounded(samples.east_km, 4), pnd=_rounded(pnd, 6),
                )
            )  # fmt: skip
            crossings += zone_crossings(samples, scenario.radars, altitude_km)
        return cls(
            plan_id=plan_id, scenario=scenario, legs=legs, crossings=crossings,
            expected_detections=plan.metrics.expected_detections,
            straight_line_expected_detections=plan.straight_line_metrics.expected_detections,
            mission_time_s=plan.metrics.mission_time_s, path_length_km=plan.metrics.path_length_km,
        )  # fmt: skip


#: A leg's end is named after a route point this close to it.
ROUTE_POINT_MATCH_KM = 0.5


def _route_point_at(scenario: Scenario, north_km: float, east_km: float) -> str | None:
    for point in scenario.route:
        if math.hypot(point.north_km - north_km, point.east_km - east_km) <= ROUTE_POINT_MATCH_KM:
            return point.name or None
    return None


def _rounded(values: FloatArray, digits: int) -> list[float]:
    return [round(float(v), digits) for v in values]


class BatchIn(StrictModel):
    """A batch study: a scenario and how its variants differ (drawn, seeded)."""

    scenario: Scenario
    variations: Variations


class BatchView(StrictModel):
    """A batch study: status, progress (variants planned of all), and when done its summary."""

    id: str
    status: BatchStatus
    created_at: float
    started_at: float | None
    finished_at: float | None
    #: {"done", "total", "failed"} variants.
    progress: dict[str, Any]
    error: str | None
    replica: str | None
    cancel_requested: bool
    #: Distributions of expected detections, time and length; each leg's spread; the sensitive
    #: legs; the nominal route among the variants' radars (planner.study.summarize).
    summary: dict[str, Any] | None
    variations: Variations

    @classmethod
    def of(cls, batch: BatchRecord) -> BatchView:
        """Return the view of a stored batch."""
        return cls(
            id=batch.id, status=batch.status, created_at=batch.created_at,
            started_at=batch.started_at, finished_at=batch.finished_at, progress=batch.progress,
            error=batch.error, replica=batch.owner, cancel_requested=batch.cancel_requested,
            summary=batch.summary,
            variations=Variations.model_validate(batch.request["variations"]),
        )  # fmt: skip
