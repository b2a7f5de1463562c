"""``lowobs fly``: plan, upload, start, then follow the vehicle and re-plan from timed updates.

The same loop as a live mission of the service, without the service: for field tests and
scripts. Updates come from a JSON file ``{"updates": [{"at_s": 900, "update": {...}}]}``, each
applied once the vehicle's plan time reaches ``at_s``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, ValidationError

from planner.document import PlanDocument
from planner.evaluation import FlightMetrics, score_track
from planner.leg.solver_processes import solver_workers
from planner.scenario import StrictModel, validation_problems
from planner.track import TrackSamples
from planner.updates import MissionUpdate
from service.live.mission import LiveMission
from service.live.records import HandoverLead, ReplanRecord
from service.mavlink.conversion import ConversionOptions
from service.mavlink.items import MissionItem
from service.mavlink.link import MavlinkLink
from service.mavlink.upload import UploadRequest, upload_plan
from service.mavlink.vehicle_state import VehicleState


class TimedUpdate(StrictModel):
    """An update, applied once the vehicle's plan time reaches ``at_s``."""

    at_s: Annotated[float, Field(ge=0, le=1e7)]
    update: MissionUpdate
    id: Annotated[str, Field(min_length=1, max_length=100)] | None = None


class UpdateSchedule(StrictModel):
    """The file of timed updates."""

    updates: Annotated[list[TimedUpdate], Field(max_length=1000)]


class ScheduleError(ValueError):
    """An updates file that cannot be read; the message names the field."""


def read_schedule(path: Path) -> UpdateSchedule:
    """Read and validate a file of timed updates.

    Raises
    ------
    ScheduleError
        Naming the file and each offending field.
    """
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
        return UpdateSchedule.model_validate(document)
    except (OSError, json.JSONDecodeError) as exc:
        raise ScheduleError(f"--updates: cannot read {str(path)!r} as JSON ({exc})") from exc
    except ValidationError as exc:
        raise ScheduleError(f"--updates {path}: {validation_problems(exc, 'updates')}") from exc


@dataclass
class FlightReport:
    """What a flight with re-planning came to."""

    records: list[ReplanRecord]
    plan: PlanDocument
    flown: FlightMetrics | None
    #: The flown track on the plan's clock (what ``flown`` scores).
    track: TrackSamples | None = None
    #: The mission in force at the end: what the vehicle holds (as uploaded).
    items: list[MissionItem] = field(default_factory=list)
    #: The rehearsal that measured the first handover lead (:meth:`LiveMission.rehearse`).
    rehearsal: ReplanRecord | None = None

    def to_json(self) -> dict[str, Any]:
        """JSON-able summary: every re-plan, the rehearsal, the flown track's score."""
        return {
            "replans": [r.to_json() for r in self.records],
            "rehearsal": None if self.rehearsal is None else self.rehearsal.to_json(),
            "flown": None if self.flown is None else self.flown.to_json(),
        }


def fly(
    plan: PlanDocument,
    request: UploadRequest,
    schedule: UpdateSchedule,
    until_s: float | None = None,
    lead: HandoverLead | None = None,
    on_record: Callable[[ReplanRecord], None] | None = None,
    on_state: Callable[[VehicleState, float | None], None] | None = None,
) -> FlightReport:
    """Upload ``plan`` and start it, then apply ``schedule`` as the vehicle flies.

    Ends when the vehicle circles the final loiter with no update left, or at plan time
    ``until_s``.
    """
    request = replace(request, verify=True, start=True)  # a live mission flies what it verified
    outcome = upload_plan(plan, request)
    options = ConversionOptions(request.profile, request.tolerance_m)
    pending = sorted(schedule.updates, key=lambda u: u.at_s)
    # Solves in worker processes, off this process's interpreter lock (bench_live, 10 flights
    # each: update -> verified p50 1.92 -> 1.38 s, p95 3.22 -> 2.15 s).
    with solver_workers(), MavlinkLink(request.connection, key=request.key) as link:
        link.wait_heartbeat(request.heartbeat_timeout_s)
        live = LiveMission(link, plan, outcome.conversion, options, lead, on_record)
        report = FlightReport(live.records, plan, None)
        while True:
            state = live.poll(0.25)
            now = live.plan_time_now_s
            if on_state is not None:
                on_state(state, now)
            if now is None:
                continue
            live.rehearse_when_ready()
            while pending and now >= pending[0].at_s:
                timed = pending.pop(0)
                live.apply(timed.update, timed.id or f"{len(live.records) + 1}")
            last = len(live.in_force.items) - 1
            if (not pending and state.current_seq == last) or (
                until_s is not None and now >= until_s
            ):
                break
        report.plan, report.items = live.plan, list(live.in_force.items)
        report.rehearsal = live.rehearsal
        report.track = live.flown_track()
        report.flown = score_track(report.track, live.plan.scenario)
    return report
