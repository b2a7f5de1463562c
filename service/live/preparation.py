"""The steps of a re-plan before anything is sent: predict, solve, convert.

:func:`prepare` makes of an update what the upload needs (or the reason there is nothing to
send) and changes nothing of the mission: :meth:`service.live.mission.LiveMission.apply`
uploads what it makes, :meth:`service.live.mission.LiveMission.rehearse` only times it.

1. **predict**: the state at the handover from the plan in force, moved onto the waypoint line
   the vehicle flies (where it is when its plan time reads the handover's);
2. **solve**: :func:`planner.replanning.replan` on the changed scenario;
3. **convert**: the remainder from the handover as items, spliced after the items in force
   (:mod:`service.mavlink.splice`).
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass

from planner.document import PlanDocument
from planner.handover import HandoverError, HandoverState, plan_offset_km, predict_handover
from planner.leg.compiled import compiling_in_background
from planner.remainder import remainder_plan
from planner.replanning import Replan, replan
from planner.updates import MissionUpdate, UpdateError, apply_update
from service.live.progress import line_position_km
from service.live.records import Laps, ReplanRecord
from service.mavlink.conversion import ConversionOptions, convert_plan
from service.mavlink.splice import MissionInForce, SplicedMission, SpliceError, splice_mission


@dataclass
class Prepared:
    """What the steps before the upload made of an update (``spliced`` None: they ended it).

    ``kept`` is the plan in force under the update's threats (None where the update was
    rejected before the solve): what the vehicle flies unless the new mission is spliced.
    """

    record: ReplanRecord
    kept: PlanDocument | None = None
    result: Replan | None = None
    handover: HandoverState | None = None
    spliced: SplicedMission | None = None


def prepare(
    plan: PlanDocument, in_force: MissionInForce, options: ConversionOptions,
    update: MissionUpdate, update_id: str, now_s: float, handover_s: float, lap: Laps,
    listening: Callable[[], AbstractContextManager[None]],
) -> Prepared:  # fmt: skip
    """Predict, solve and convert ``update`` for a handover at plan time ``handover_s``.

    ``plan`` and ``in_force`` are the plan in force and the items the vehicle holds for it,
    ``now_s`` the vehicle's plan time, ``lap`` times each step, and ``listening`` keeps the
    vehicle's telemetry read while the solve and the conversion compute.
    """
    # The vehicle flies the waypoint line, not the plan's curve, and its plan time is read
    # off that line: when it reads the handover's time, the vehicle is on the line there.
    # The report's own offset from the curve does not persist to the handover (the chord's
    # sagitta where it was; measured 90 m to the left at 500 s on fig9, which, carried to
    # the handover 400 s on, started the re-plan beside the line and the vehicle swung
    # 120-280 m out to join it).
    on_line = line_position_km(in_force.waypoints, handover_s)
    try:
        offset = plan_offset_km(plan, handover_s, on_line)
        handover = predict_handover(plan, handover_s, offset)
        scenario = apply_update(plan.scenario, update, handover.first_leg_ahead)
    except (HandoverError, UpdateError) as exc:
        return Prepared(ReplanRecord(update_id, "rejected", str(exc), now_s, timings_s=lap.timings))
    lap("predict")
    # A shape met for the first time is compiled beside the solve, not before it: the first
    # four-radar re-plan of a flight waited 29 s for gcc and missed its handover.
    with listening(), compiling_in_background():
        result = replan(plan, scenario, update, handover)
    lap("solve")
    legs = result.document.legs
    record = ReplanRecord(
        update_id, "kept", result.reason, now_s, handover.time_s, result.replanned,
        result.kept, lap.timings, result.remainder_cost, result.old_remainder_cost,
        [f"leg {i} {a.line()}" for i in result.replanned for a in legs[i].attempts],
    )  # fmt: skip
    # Whatever becomes of the new mission, the threats in force are the new ones (the next
    # update and the flown score need them); the plan flown changes only with a splice.
    kept = (
        result.document if not result.replanned else plan.model_copy(update={"scenario": scenario})
    )
    if not result.accepted:
        return Prepared(record, kept)
    try:
        with listening():
            remainder = convert_plan(remainder_plan(result.document, handover.time_s), options)
            spliced = splice_mission(in_force, remainder, handover.time_s)
    except (SpliceError, HandoverError, ValueError) as exc:
        record.outcome, record.reason = "failed", f"conversion: {exc}"
        return Prepared(record, kept)
    lap("convert")
    return Prepared(record, kept, result, handover, spliced)
