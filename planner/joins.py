"""Where a re-plan's legs meet: a kept leg flown later, a re-planned leg joined to a kept one.

A re-plan (:mod:`planner.replanning`) keeps the legs its change does not reach and re-solves the
others. A kept leg is flown from wherever the leg before now ends in time (:func:`moved_to`); a
re-planned leg followed by a kept one is solved to end where that one starts, heading as it does
(:func:`joining`: to :data:`EXACT_JOIN_RADIUS_KM` at once from its previous flight alone, else
first to :data:`JOIN_RADIUS_KM` and :data:`JOIN_HEADING_DEG`, then warm to the exact join),
checked by :func:`joins`; the leg flown at the handover is the
plan in force's up to it and the re-planned part after (:func:`spliced_leg`).
"""

from __future__ import annotations

import math

from planner.document import LegDocument, SamplesDocument
from planner.evaluation import score_track
from planner.leg.judging import reference_cost
from planner.leg.problem import LegBoundary
from planner.leg.results import LegResult
from planner.scenario import Scenario
from planner.track import TrackSamples

#: A re-planned leg is first solved to join the kept leg after it within this distance of its
#: first point...
JOIN_RADIUS_KM = 0.05
#: ... and within this angle of its first heading (a 2 degree kink at 5 km radius: 175 m of turn).
JOIN_HEADING_DEG = 2.0
#: Then again, warm from that solve, to join within this distance and angle
#: (:data:`EXACT_JOIN_HEADING_DEG`); a leg solved from its previous flight alone is held to it
#: from the start. The first solve's optimum sits on its bounds: 50 m and 2 degrees off, which
#: the waypoints turned into a 10-12 degree corner at T2 in fig9 re-plans (the conversion's
#: bound there: 8 degrees). Solved this tight from the start with bows around a pop-up, one of
#: seven re-plans lost its way round it (54.5 expected detections by it, 0 with two steps);
#: warm, the second solve took 16-34 iterations (0.05-0.18 s) in all seven and kept each one's
#: exposure, at 0.1-1.9 % more cost on the leg.
EXACT_JOIN_RADIUS_KM = 0.002
#: The exact join's angle.
EXACT_JOIN_HEADING_DEG = 0.2


def moved_to(leg: LegDocument, start_s: float) -> LegDocument:
    """Return a kept leg flown from ``start_s`` (the legs before it took longer or shorter)."""
    dt_s = start_s - float(leg.samples.t_s[0])
    if dt_s == 0.0:
        return leg
    times = [t + dt_s for t in leg.samples.t_s]
    times[0] = start_s  # exactly the previous leg's end, so the samples join
    trajectory = leg.trajectory
    if trajectory is not None:
        trajectory = trajectory.model_copy(update={"start_time_s": start_s})
    return leg.model_copy(
        update={
            "samples": leg.samples.model_copy(update={"t_s": times}),
            "trajectory": trajectory,
            "event_times_s": [t + dt_s for t in leg.event_times_s],
        }
    )


def joins(
    leg: LegResult, kept: LegDocument, radius_km: float = JOIN_RADIUS_KM,
    heading_deg: float = JOIN_HEADING_DEG,
) -> bool:  # fmt: skip
    """Whether ``leg`` ends where ``kept`` starts, heading as it does (within the join bounds)."""
    if leg.status != "succeeded":
        return False  # a straight flight ends at the point, heading wherever it comes from
    end, start = leg.samples, kept.track()
    gap_km = math.dist((end.north_km[-1], end.east_km[-1]), (start.north_km[0], start.east_km[0]))
    turn_rad = math.remainder(float(end.heading_rad[-1] - start.heading_rad[0]), 2 * math.pi)
    # The solver holds the bounds at its points; the sampled end may sit a hair beyond them.
    return gap_km <= 2 * radius_km and math.degrees(abs(turn_rad)) <= 2 * heading_deg


def joining(
    scenario: Scenario, boundary: LegBoundary, kept: LegDocument,
    radius_km: float = JOIN_RADIUS_KM, heading_deg: float = JOIN_HEADING_DEG,
) -> tuple[Scenario, LegBoundary]:  # fmt: skip
    """Return the leg's problem ending where ``kept`` starts, heading as it does."""
    start = kept.track()
    speed = math.hypot(start.velocity_north_km_s[0], start.velocity_east_km_s[0])
    joined = LegBoundary(
        boundary.start_km,
        (float(start.north_km[0]), float(start.east_km[0])),
        (float(start.velocity_north_km_s[0]) / speed, float(start.velocity_east_km_s[0]) / speed),
        boundary.initial_velocity_km_s,
        boundary.initial_heading_rad,
    )
    solver = scenario.solver.model_copy(
        update={"final_radius_km": radius_km, "final_heading_tolerance_deg": heading_deg}
    )
    return scenario.model_copy(update={"solver": solver}), joined


def spliced_leg(
    scenario: Scenario, before: LegDocument, after: LegDocument, t_s: float
) -> LegDocument:
    """One route leg: the plan in force's until ``t_s``, then the re-planned part."""
    head = before.track().between(end_s=t_s - 1e-6)  # the sample at t_s is the new part's
    samples = TrackSamples.concatenate([head, after.track()]) if head.t_s.size else after.track()
    metrics = score_track(samples, scenario)
    return after.model_copy(
        update={
            "samples": SamplesDocument.of(samples),
            "metrics": metrics,
            "final_time_s": float(samples.t_s[-1] - samples.t_s[0]),
            "reference_cost": reference_cost(scenario, metrics, samples),
            "trajectory": None,  # two splines joined: the document's spline is the samples'
            "detour": None,
            "solve_state": None,  # the new part's solve: not of the whole leg
        }
    )
