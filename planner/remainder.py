"""What a plan flies from a moment on, as a plan of its own: the part a mission splice converts.

A live mission's splice (:mod:`service.mavlink.splice`) keeps the items in force up to the
handover and converts the rest from :func:`remainder_plan`: a route that starts at the point
flown at the handover, its first leg the rest of the leg flown then.
"""

from __future__ import annotations

from planner.document import PlanDocument, SamplesDocument
from planner.ends import flown_route
from planner.evaluation import score_track
from planner.handover import HandoverError, leg_at
from planner.leg.judging import reference_cost
from planner.scenario import RoutePoint, Scenario
from planner.track import TrackSamples

#: The name of the route point a remainder starts from.
HANDOVER_POINT_NAME = "handover"


def remainder_plan(plan: PlanDocument, from_s: float) -> PlanDocument:
    """Return what ``plan`` flies from mission time ``from_s`` on, as a plan of its own.

    Its route starts at the point flown at ``from_s`` (named :data:`HANDOVER_POINT_NAME`) and
    goes on through the rest of the plan's route; its first leg is the rest of the leg flown
    then. No take-off (the vehicle is flying). What a mission splice converts to items.
    """
    index = leg_at(plan, from_s)
    first = plan.legs[index]
    samples = first.track().between(from_s)
    if samples.t_s.size < 2:
        raise HandoverError(
            f"from_s: got {from_s:.6g}, expected a time at least 1 s before the end of leg "
            f"{index} ({float(first.samples.t_s[-1]):.6g} s)"
        )
    scenario = plan.scenario
    start = RoutePoint(
        name=HANDOVER_POINT_NAME,
        north_km=float(samples.north_km[0]),
        east_km=float(samples.east_km[0]),
    )
    # The route flown, without the loiter point flown_route adds (it adds it again, from the
    # same last point); a return home is a point of the route like any other.
    flown = flown_route(scenario)
    returns = 1 if scenario.ends.finish == "return" else 0
    base = flown[: len(scenario.route) + returns]
    ahead = base[index + 1 :] or flown[index + 1 :]
    remainder = Scenario.model_validate(
        {
            **scenario.model_dump(),
            "route": [p.model_dump() for p in (start, *ahead)],
            "ends": {**scenario.ends.model_dump(), "takeoff": False, "finish": "loiter"},
        }
    )
    metrics = score_track(samples, scenario)
    legs = [
        first.model_copy(
            update={
                "index": 0,
                "samples": SamplesDocument.of(samples),
                "metrics": metrics,
                "final_time_s": float(samples.t_s[-1] - samples.t_s[0]),
                "reference_cost": reference_cost(scenario, metrics, samples),
                "trajectory": None,
                "detour": None,
            }
        ),
        *(leg.model_copy(update={"index": k + 1}) for k, leg in enumerate(plan.legs[index + 1 :])),
    ]
    return PlanDocument(
        scenario=remainder,
        succeeded=all(leg.status in ("succeeded", "straight_line") for leg in legs),
        legs=legs,
        metrics=score_track(TrackSamples.concatenate([leg.track() for leg in legs]), scenario),
        straight_line_metrics=plan.straight_line_metrics,
        planning_time_s=plan.planning_time_s,
    )
