"""How a leg's solves are judged: on the reference evaluator, against the flights it could fly.

Every attempt is scored on the tables (:func:`reference_cost`), never only on the smooth model
it was optimised on, and the chosen solve is compared with flying the leg straight from its
initial heading (:class:`LegReferences`); :func:`judge` picks the status.
"""

from __future__ import annotations

from dataclasses import dataclass

from planner.detour import zone_disks
from planner.evaluation import FlightMetrics, score_track
from planner.leg.problem import LegBoundary
from planner.leg.results import LegStatus
from planner.limits import LimitMargins
from planner.scenario import Scenario
from planner.track import TrackSamples, resample_polyline, time_integral, turn_then_straight
from planner.zone_free import shortest_zone_free_path

#: A start within this fraction of the shortest zone-free flight's cost ends a leg's starts.
UNSEEN_FLOOR_TOLERANCE = 0.02


def reference_cost(scenario: Scenario, metrics: FlightMetrics, samples: TrackSamples) -> float:
    """Evaluate the leg objective on the reference model instead of the smooth one."""
    objective = scenario.objective
    if objective.kind == "risk":
        return (
            objective.time_weight * metrics.mission_time_s
            + objective.risk_weight * metrics.expected_detections
        )
    # Paper: W_t T + integral (W_u v^2 - W_p PND) dt, PND from the tables.
    pnd_integral = metrics.pnd_mean * metrics.mission_time_s
    speed_integral = time_integral(samples.speed_km_s**2, samples.t_s)
    return (
        objective.time_weight * metrics.mission_time_s
        + objective.speed_weight * speed_integral
        - objective.pnd_weight * pnd_integral
    )


@dataclass(frozen=True)
class ScoredFlight:
    """A sampled flight with its reference metrics and cost."""

    samples: TrackSamples
    metrics: FlightMetrics
    cost: float

    @property
    def limits(self) -> LimitMargins:
        """The flight's worst margins against the vehicle's limits."""
        assert self.metrics.limits is not None  # score_track always checks them
        return self.metrics.limits

    @classmethod
    def of(cls, samples: TrackSamples, scenario: Scenario) -> ScoredFlight:
        """Score ``samples`` on the reference evaluator."""
        metrics = score_track(samples, scenario)
        return cls(samples, metrics, reference_cost(scenario, metrics, samples))


@dataclass(frozen=True)
class LegReferences:
    """What a leg's solves are measured against.

    Attributes
    ----------
    straight
        The straight line at top speed (reported).
    flyable
        Flying the leg straight from its initial heading: a minimum-radius turn toward the end,
        then the straight line (the straight line itself when the heading is free). The leg's
        status is judged against this, which the aircraft can actually fly.
    floor_cost
        A reference cost no track of the leg can beat (top speed, unseen).
    unseen_floor_cost
        With the risk objective, the cost of the shortest zone-free path at top speed (None when
        an end is inside a zone, or with the paper's objective): no unseen track beats it.
    """

    straight: ScoredFlight
    flyable: ScoredFlight
    floor_cost: float
    unseen_floor_cost: float | None = None

    @classmethod
    def of(cls, scenario: Scenario, boundary: LegBoundary, t0_s: float) -> LegReferences:
        """Return the references of one leg starting at mission time ``t0_s``."""
        vehicle = scenario.vehicle
        line = resample_polyline([boundary.start_km, boundary.end_km], vehicle.speed_max_km_s, t0_s)
        straight = ScoredFlight.of(line, scenario)
        heading = boundary.imposed_heading_rad
        flyable = (
            ScoredFlight.of(
                turn_then_straight(
                    boundary.start_km,
                    heading,
                    boundary.end_km,
                    vehicle.min_turn_radius_km,
                    vehicle.speed_max_km_s,
                    t0_s,
                ),
                scenario,
            )
            if heading is not None
            else straight
        )
        return cls(
            straight, flyable, _lower_bound_cost(scenario, boundary),
            _unseen_lower_bound_cost(scenario, boundary),
        )  # fmt: skip

    @property
    def flyable_differs(self) -> bool:
        """Whether the flyable flight is not just the straight line (a start of its own)."""
        return self.flyable is not self.straight

    def reaches_floor(self, cost: float) -> bool:
        """Whether ``cost`` is at a floor, so the other starts can stop.

        The floor (nothing beats it), or within :data:`UNSEEN_FLOOR_TOLERANCE` of the shortest
        zone-free flight: no unseen track beats that, and a seen one would have to save more
        time than its detections cost (a heuristic, not a bound: fig7 stops one start early
        on it, with the same plan).
        """
        if cost <= self.floor_cost * (1 + 1e-3):
            return True
        unseen = self.unseen_floor_cost
        return unseen is not None and cost <= unseen * (1 + UNSEEN_FLOOR_TOLERANCE)


def _unseen_lower_bound_cost(scenario: Scenario, boundary: LegBoundary) -> float | None:
    """Return the risk objective's cost of the shortest zone-free path at top speed, or None."""
    if scenario.objective.kind != "risk":
        return None
    path = shortest_zone_free_path(boundary.start_km, boundary.end_km, zone_disks(scenario.radars))
    if path is None:
        return None
    reach_km = max(path.length_km - scenario.solver.final_radius_km, 0.0)
    return scenario.objective.time_weight * reach_km / scenario.vehicle.speed_max_km_s


def _lower_bound_cost(scenario: Scenario, boundary: LegBoundary) -> float:
    """Return a reference cost no track of the leg can beat (top speed, no detection)."""
    objective, vehicle = scenario.objective, scenario.vehicle
    reach_km = max(boundary.length_km - scenario.solver.final_radius_km, 0.0)
    fastest_s = reach_km / vehicle.speed_max_km_s
    if objective.kind == "risk":
        return objective.time_weight * fastest_s
    return objective.time_weight * fastest_s - objective.pnd_weight * (
        reach_km / vehicle.speed_min_km_s
    )


def judge(
    best_converged: ScoredFlight | None, references: LegReferences, straight_is_option: bool
) -> LegStatus:
    """Return the leg's status: failed, succeeded, or straight_line (the flyable flight is better).

    Where the straight flight is no option it is never chosen: with temporal events (it ignores
    the signature limits of the high-PND periods, which the optimised track keeps), and for a
    re-planned leg that must end on the kept leg after it (it joins nothing).
    """
    if best_converged is None:
        return "failed"
    if best_converged.cost > references.flyable.cost * (1 + 1e-9) and straight_is_option:
        # The reference evaluator decides: the optimiser's best is worse than just flying the
        # leg (seen on fig9 leg 5, which starts inside a zone pointing at its radar: the spline
        # cannot turn as tightly as the minimum-radius arc does).
        return "straight_line"
    return "succeeded"
