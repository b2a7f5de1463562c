"""Planning a whole mission: legs in receding-horizon order, multi-start, honest scoring."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from planner.evaluation import (
    FlightMetrics,
    TrackSamples,
    resample_polyline,
    score_track,
    time_integral,
)
from planner.scenario import Scenario
from planner.transcription import (
    LegBoundary,
    LegProblem,
    LegShape,
    LegSolution,
    LegTranscription,
    transcription_for,
)

#: Lateral clearance (km) beyond a zone's edge that the side-stepping initial guesses aim for.
GUESS_CLEARANCE_KM = 15.0
MAX_STARTS = 5

LegStatus = Literal["succeeded", "failed", "worse_than_straight_line"]
Progress = Callable[[str], None]


@dataclass
class Attempt:
    """One IPOPT solve of a leg from one initial guess."""

    lateral_offset_km: float
    ipopt_status: str
    iterations: int
    solve_time_s: float
    reference_cost: float | None


@dataclass
class LegResult:
    """The chosen solution of one leg, with every attempt that was made.

    ``status`` is ``succeeded`` when IPOPT converged and the result scores no worse than the
    straight leg on the reference evaluator, ``worse_than_straight_line`` when it converged but
    scores worse (the samples are still the optimised ones, so that nothing is hidden), and
    ``failed`` when no start converged (then the samples are those of the best failed attempt,
    and must not be flown).
    """

    index: int
    status: LegStatus
    ipopt_status: str
    iterations: int
    solve_time_s: float
    final_time_s: float
    cost: float
    reference_cost: float
    straight_line_reference_cost: float
    samples: TrackSamples
    metrics: FlightMetrics
    attempts: list[Attempt] = field(default_factory=list)
    solution: LegSolution | None = field(default=None, repr=False)

    def to_json(self) -> dict[str, Any]:
        """Return the ``legs[i]`` object of the plan JSON."""
        return {
            "index": self.index,
            "status": self.status,
            "ipopt_status": self.ipopt_status,
            "iterations": self.iterations,
            "solve_time_s": self.solve_time_s,
            "final_time_s": self.final_time_s,
            "cost": self.cost,
            "event_times_s": (
                (self.samples.t_s[0] + self.solution.event_times_s).tolist()
                if self.solution is not None
                else []
            ),
            "reference_cost": self.reference_cost,
            "straight_line_reference_cost": self.straight_line_reference_cost,
            "attempts": [a.__dict__ for a in self.attempts],
            "samples": self.samples.to_json(),
            "metrics": self.metrics.to_json(),
        }


@dataclass
class MissionPlan:
    """A planned mission: its legs, the whole flight's metrics and the straight route's."""

    scenario: Scenario
    legs: list[LegResult]
    metrics: FlightMetrics
    straight_line_metrics: FlightMetrics

    @property
    def succeeded(self) -> bool:
        """Every leg converged and beats or equals its straight leg."""
        return all(leg.status == "succeeded" for leg in self.legs)

    @property
    def samples(self) -> TrackSamples:
        """The whole flight's samples."""
        return TrackSamples.concatenate([leg.samples for leg in self.legs])

    def to_json(self) -> dict[str, Any]:
        """Return the plan document written by ``lowobs plan --json``."""
        return {
            "scenario": self.scenario.model_dump(mode="json"),
            "succeeded": self.succeeded,
            "legs": [leg.to_json() for leg in self.legs],
            "metrics": self.metrics.to_json(),
            "straight_line_metrics": self.straight_line_metrics.to_json(),
        }


def _unit(dn: float, de: float) -> tuple[float, float]:
    length = math.hypot(dn, de)
    return dn / length, de / length


def leg_boundary(scenario: Scenario, index: int, previous: LegResult | None) -> LegBoundary:
    """Endpoints and initial conditions of leg ``index`` (receding horizon, Sec. III.E)."""
    route = scenario.route
    end = (route[index + 1].north_km, route[index + 1].east_km)
    if index + 2 < len(route):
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


def lateral_offsets(scenario: Scenario, boundary: LegBoundary) -> list[float]:
    """Initial-guess bows: straight, then either side of every radar whose zone is near the leg."""
    (n0, e0), (nf, ef) = boundary.start_km, boundary.end_km
    length = boundary.length_km
    un, ue = (nf - n0) / length, (ef - e0) / length
    offsets = [0.0]
    for radar in scenario.radars:
        along = (radar.north_km - n0) * un + (radar.east_km - e0) * ue
        right = -(radar.north_km - n0) * ue + (radar.east_km - e0) * un  # right of travel > 0
        reach = radar.engagement_radius_km + GUESS_CLEARANCE_KM
        if -reach < along < length + reach and abs(right) < reach:
            # A half-sine bow of amplitude a passes the radar at about a * sin(pi * along / L).
            bulge = max(math.sin(math.pi * min(max(along / length, 0.1), 0.9)), 0.3)
            offsets += [(right + reach) / bulge, (right - reach) / bulge]
    unique: list[float] = []
    for o in offsets:
        if all(abs(o - u) > 5.0 for u in unique):
            unique.append(o)
    return unique[:MAX_STARTS]


def sample_leg(transcription: LegTranscription, solution: LegSolution, t0_s: float) -> TrackSamples:
    """Sample a solved leg at 1 s (and at its end), times from the mission start."""
    final_time = solution.final_time_s
    t_local = np.unique(np.concatenate([np.arange(0.0, final_time, 1.0), [final_time]]))
    tau = t_local / final_time
    basis = transcription.basis
    cn, ce = solution.coefficients_north, solution.coefficients_east
    return TrackSamples(
        t_s=t0_s + t_local,
        north_km=basis.evaluate(cn, tau),
        east_km=basis.evaluate(ce, tau),
        velocity_north_km_s=basis.evaluate(cn, tau, 1) / final_time,
        velocity_east_km_s=basis.evaluate(ce, tau, 1) / final_time,
    )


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


def plan_leg(
    scenario: Scenario,
    index: int,
    previous: LegResult | None,
    t0_s: float,
    progress: Progress | None = None,
) -> LegResult:
    """Solve leg ``index`` from each initial guess and keep the best reference-scored success."""
    boundary = leg_boundary(scenario, index, previous)
    shape = LegShape.of(
        len(scenario.radars),
        scenario.solver,
        scenario.guidance,
        scenario.objective,
        scenario.temporal,
    )
    transcription = transcription_for(shape)
    vehicle = scenario.vehicle
    offsets = lateral_offsets(scenario, boundary) if scenario.solver.multistart else [0.0]
    straight = resample_polyline([boundary.start_km, boundary.end_km], vehicle.speed_max_km_s, t0_s)
    straight_metrics = score_track(straight, scenario)
    straight_cost = reference_cost(scenario, straight_metrics, straight)
    attempts: list[Attempt] = []
    best: tuple[float, LegSolution, TrackSamples, FlightMetrics] | None = None
    fallback: tuple[float, LegSolution, TrackSamples, FlightMetrics] | None = None
    problem = LegProblem(
        boundary, vehicle, scenario.radars, scenario.objective, scenario.solver, scenario.temporal
    )
    for offset in offsets:
        solution = transcription.solve(problem, transcription.guess(boundary, offset))
        samples = sample_leg(transcription, solution, t0_s)
        metrics = score_track(samples, scenario)
        cost = reference_cost(scenario, metrics, samples)
        attempts.append(
            Attempt(offset, solution.ipopt_status, solution.iterations, solution.solve_time_s, cost)
        )
        candidate = (cost, solution, samples, metrics)
        if solution.success and (best is None or cost < best[0]):
            best = candidate
        if fallback is None or cost < fallback[0]:
            fallback = candidate
        if progress:
            progress(f"leg {index + 1} start {len(attempts)}/{len(offsets)}")
    chosen = best if best is not None else fallback
    assert chosen is not None  # at least one start always runs
    cost, solution, samples, metrics = chosen
    status: LegStatus
    if best is None:
        status = "failed"
    elif cost > straight_cost * (1 + 1e-9):
        status = "worse_than_straight_line"
    else:
        status = "succeeded"
    return LegResult(
        index=index,
        status=status,
        ipopt_status=solution.ipopt_status,
        iterations=solution.iterations,
        solve_time_s=sum(a.solve_time_s for a in attempts),
        final_time_s=solution.final_time_s,
        cost=solution.cost,
        reference_cost=cost,
        straight_line_reference_cost=straight_cost,
        samples=samples,
        metrics=metrics,
        attempts=attempts,
        solution=solution,
    )


def plan_mission(scenario: Scenario, progress: Progress | None = None) -> MissionPlan:
    """Plan every leg of ``scenario`` in order, each from where the previous one ended."""
    legs: list[LegResult] = []
    t0 = 0.0
    for index in range(len(scenario.route) - 1):
        leg = plan_leg(scenario, index, legs[-1] if legs else None, t0, progress)
        legs.append(leg)
        t0 = float(leg.samples.t_s[-1])
    vehicle = scenario.vehicle
    flight = TrackSamples.concatenate([leg.samples for leg in legs])
    metrics = score_track(flight, scenario)
    straight = resample_polyline(
        [(p.north_km, p.east_km) for p in scenario.route], vehicle.speed_max_km_s
    )
    straight_metrics = score_track(straight, scenario)
    return MissionPlan(scenario, legs, metrics, straight_metrics)
