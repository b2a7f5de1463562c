"""Planning a whole mission: legs in receding-horizon order (Sec. III.E), scored honestly."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from planner.document import LegDocument, PlanDocument
from planner.ends import flown_route
from planner.evaluation import FlightMetrics, score_track
from planner.leg.planning import plan_leg
from planner.leg.problem import LegBoundary
from planner.leg.results import LegResult
from planner.scenario import RoutePoint, Scenario
from planner.track import TrackSamples, resample_polyline


@dataclass(frozen=True)
class PlanProgress:
    """Where a mission's planning is: legs done of all, and starts done of the current leg's."""

    leg: int
    legs: int
    starts_done: int
    starts: int

    @property
    def legs_done(self) -> int:
        """Legs finished (the current one counts once all its starts are done)."""
        return self.leg + (1 if self.starts_done == self.starts else 0)

    def __str__(self) -> str:
        return f"leg {self.leg + 1}/{self.legs} start {self.starts_done}/{self.starts}"


#: Called after every start of every leg.
PlanProgressCallback = Callable[[PlanProgress], None]


@dataclass
class MissionPlan:
    """A planned mission: its legs, the whole flight's metrics and the straight route's."""

    scenario: Scenario
    legs: list[LegResult]
    metrics: FlightMetrics
    straight_line_metrics: FlightMetrics
    planning_time_s: float | None = None

    @property
    def succeeded(self) -> bool:
        """Every leg converged and flies the better of its optimum and its straight flight."""
        return all(leg.status in ("succeeded", "straight_line") for leg in self.legs)

    @property
    def samples(self) -> TrackSamples:
        """The whole flight's samples."""
        return TrackSamples.concatenate([leg.samples for leg in self.legs])

    def to_document(self) -> PlanDocument:
        """Return the plan document (what ``lowobs plan --json`` writes, the service reads)."""
        return PlanDocument(
            scenario=self.scenario,
            succeeded=self.succeeded,
            legs=[LegDocument.of(leg, self.scenario) for leg in self.legs],
            metrics=self.metrics,
            straight_line_metrics=self.straight_line_metrics,
            planning_time_s=self.planning_time_s,
        )

    def to_json(self) -> dict[str, Any]:
        """Return the plan document as JSON-able data."""
        return self.to_document().model_dump(mode="json")


def _unit(dn: float, de: float) -> tuple[float, float]:
    length = math.hypot(dn, de)
    return dn / length, de / length


def leg_boundary(
    scenario: Scenario, index: int, previous: LegResult | None,
    route: Sequence[RoutePoint] | None = None,
) -> LegBoundary:  # fmt: skip
    """Endpoints and initial conditions of leg ``index`` (receding horizon, Sec. III.E).

    ``route`` is the route flown (:func:`planner.ends.flown_route`, the default).
    """
    route = flown_route(scenario) if route is None else route
    end = (route[index + 1].north_km, route[index + 1].east_km)
    # The scenario's own legs look ahead only within the scenario's route: its last point is
    # reached as the paper reaches it (along the inbound leg), and the way to the final loiter
    # or home is planned from there, not the other way round.
    if index + 2 < len(route) and index + 2 != len(scenario.route):
        after = route[index + 2]
        next_dir = _unit(after.north_km - end[0], after.east_km - end[1])
    else:
        before = route[index]
        next_dir = _unit(end[0] - before.north_km, end[1] - before.east_km)
    if previous is None:
        heading = scenario.vehicle.initial_heading_deg
        return LegBoundary(
            (route[0].north_km, route[0].east_km),
            end,
            next_dir,
            None,
            math.radians(heading) if heading is not None else None,
        )
    last = previous.samples
    return LegBoundary(
        (float(last.north_km[-1]), float(last.east_km[-1])),
        end,
        next_dir,
        (float(last.velocity_north_km_s[-1]), float(last.velocity_east_km_s[-1])),
        None,
    )


def straight_route(scenario: Scenario) -> TrackSamples:
    """Return the flown route straight from point to point at top speed (what a plan beats)."""
    route = flown_route(scenario)
    return resample_polyline(
        [(p.north_km, p.east_km) for p in route], scenario.vehicle.speed_max_km_s
    )


def plan_mission(scenario: Scenario, progress: PlanProgressCallback | None = None) -> MissionPlan:
    """Plan every leg of ``scenario`` in order, each from where the previous one ended.

    Parameters
    ----------
    scenario
        The mission document.
    progress
        Called after every start of every leg (CLI progress bars, the service's job progress;
        raising from it abandons the plan).

    Returns
    -------
    MissionPlan
        Every leg's result, scored on the tables, beside the straight route's score.
    """
    started = time.perf_counter()
    legs: list[LegResult] = []
    t0 = 0.0
    route = flown_route(scenario)
    n_legs = len(route) - 1
    for index in range(n_legs):

        def starts_done(done: int, total: int, index: int = index) -> None:
            if progress:
                progress(PlanProgress(index, n_legs, done, total))

        boundary = leg_boundary(scenario, index, legs[-1] if legs else None, route)
        leg = plan_leg(scenario, index, boundary, t0, starts_done)
        legs.append(leg)
        t0 = float(leg.samples.t_s[-1])
    flight = TrackSamples.concatenate([leg.samples for leg in legs])
    return MissionPlan(
        scenario,
        legs,
        score_track(flight, scenario),
        score_track(straight_route(scenario), scenario),
        time.perf_counter() - started,
    )
