"""Planning a whole mission: legs in receding-horizon order, multi-start, honest scoring."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from planner.evaluation import (
    FlightMetrics,
    FloatArray,
    TrackSamples,
    detection_profile,
    resample_polyline,
    score_track,
    time_integral,
    turn_then_straight,
)
from planner.scenario import Radar, Scenario, Temporal
from planner.transcription import (
    EVENT_EDGE_WIDTH_TAU,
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
#: A radar left out of a leg's NLP must stay this far (km) beyond its zone's edge, or the leg is
#: solved again with every radar. The optimiser's zone edge is a tanh 0.5 km wide, so at 5 km its
#: contribution is below e^-20.
OMITTED_RADAR_MARGIN_KM = 5.0

LegStatus = Literal["succeeded", "straight_line", "failed"]


@dataclass(frozen=True)
class PlanProgress:
    """Where a mission's planning is: legs done of all, and starts done of the current leg's."""

    leg: int
    legs: int
    starts_done: int
    starts: int

    def __str__(self) -> str:
        return f"leg {self.leg + 1}/{self.legs} start {self.starts_done}/{self.starts}"


Progress = Callable[[PlanProgress], None]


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

    ``status`` is ``succeeded`` when IPOPT converged and the result scores no worse on the
    reference evaluator than flying the leg straight from its initial heading (a minimum-radius
    turn toward the end, then the straight line: :func:`turn_then_straight`; just the straight
    line when the heading is free); ``straight_line`` when IPOPT converged but that straight
    flight scores better, so the leg flies it (its samples are the straight flight's, and
    ``attempts`` keep what the optimiser found; never with temporal events, whose signature
    limits the straight flight ignores); and ``failed`` when no start converged (then the samples
    are those of the best failed attempt, and must not be flown).

    ``ipopt_status``, ``iterations`` and ``cost`` (the NLP's objective, s) are the chosen
    solve's; ``final_time_s`` and ``reference_cost`` are the flown samples'.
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
    turn_then_straight_reference_cost: float
    samples: TrackSamples
    metrics: FlightMetrics
    attempts: list[Attempt] = field(default_factory=list)
    #: Indices of the radars the leg's NLP modelled (all are scored).
    modelled_radars: list[int] = field(default_factory=list)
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
                if self.solution is not None and self.status != "straight_line"
                else []
            ),
            "reference_cost": self.reference_cost,
            "straight_line_reference_cost": self.straight_line_reference_cost,
            "turn_then_straight_reference_cost": self.turn_then_straight_reference_cost,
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
        """Every leg converged and flies the better of its optimum and its straight flight."""
        return all(leg.status in ("succeeded", "straight_line") for leg in self.legs)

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


def _distance_to_leg_km(boundary: LegBoundary, north_km: float, east_km: float) -> float:
    (n0, e0), (nf, ef) = boundary.start_km, boundary.end_km
    length = boundary.length_km
    along = min(max(((north_km - n0) * (nf - n0) + (east_km - e0) * (ef - e0)) / length, 0), length)
    return math.hypot(
        n0 + along * (nf - n0) / length - north_km, e0 + along * (ef - e0) / length - east_km
    )


def relevant_radars(scenario: Scenario, boundary: LegBoundary) -> list[int]:
    """Return the indices of the radars a leg's NLP models (zones reaching into its corridor).

    The corridor bounds the track's distance from the leg's line, so a zone farther than that
    cannot be entered by a track that stays between the leg's ends; :func:`plan_leg` checks the
    solved track against the others and re-solves with every radar if it came near one.
    """
    reach = scenario.solver.corridor_km
    return [
        k
        for k, radar in enumerate(scenario.radars)
        if _distance_to_leg_km(boundary, radar.north_km, radar.east_km)
        <= radar.engagement_radius_km + reach
    ]


def lateral_offsets(
    scenario: Scenario, boundary: LegBoundary, radar_indices: list[int] | None = None
) -> list[float]:
    """Initial-guess bows: straight, then either side of every radar whose zone is near the leg.

    Bows are clipped to 95 % of the corridor so that every guess satisfies it.
    """
    (n0, e0), (nf, ef) = boundary.start_km, boundary.end_km
    length = boundary.length_km
    un, ue = (nf - n0) / length, (ef - e0) / length
    limit = 0.95 * scenario.solver.corridor_km
    offsets = [0.0]
    indices = range(len(scenario.radars)) if radar_indices is None else radar_indices
    for radar in (scenario.radars[k] for k in indices):
        along = (radar.north_km - n0) * un + (radar.east_km - e0) * ue
        right = -(radar.north_km - n0) * ue + (radar.east_km - e0) * un  # right of travel > 0
        reach = radar.engagement_radius_km + GUESS_CLEARANCE_KM
        if -reach < along < length + reach and abs(right) < reach:
            # A half-sine bow of amplitude a passes the radar at about a * sin(pi * along / L).
            bulge = max(math.sin(math.pi * min(max(along / length, 0.1), 0.9)), 0.3)
            offsets += [
                min(max(o, -limit), limit)
                for o in ((right + reach) / bulge, (right - reach) / bulge)
            ]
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


def low_pnd_cover(
    scenario: Scenario, radars: list[Radar], samples: TrackSamples, shape: LegShape
) -> FloatArray:
    """Return event durations whose low-PND periods cover a track's breaches of the limit.

    Durations are fractions of the leg; a breach is a signature over the high-PND limit inside a
    zone, by the tables, and the low periods cover them as far as they can.

    Periods alternate high, low, high, ...; the stretches of violation, merged until there are
    no more than low periods, each get one low period (at most ``low_pnd_max_fraction`` long,
    centred on the stretch if it is longer); periods left over get length 0.
    """
    temporal = scenario.temporal
    n = shape.temporal_events
    profile = detection_profile(samples, radars, scenario.vehicle.altitude_km)
    radius = np.array([[r.engagement_radius_km] for r in radars])
    over = np.any(
        (profile.horizontal_range_km <= radius)
        & (profile.signature > temporal.high_pnd_signature_max),
        axis=0,
    )
    tau = (samples.t_s - samples.t_s[0]) / (samples.t_s[-1] - samples.t_s[0])
    edges = np.flatnonzero(np.diff(np.concatenate([[0], over.astype(int), [0]])))
    stretches = [
        [float(tau[a]), float(tau[b - 1])] for a, b in zip(edges[::2], edges[1::2], strict=True)
    ]
    while len(stretches) > n // 2:  # merge across the shortest gap
        gaps = [b[0] - a[1] for a, b in itertools.pairwise(stretches)]
        k = int(np.argmin(gaps))
        stretches[k : k + 2] = [[stretches[k][0], stretches[k + 1][1]]]
    if not stretches:
        equal: FloatArray = np.full(n, 1.0 / n)
        return equal
    margin = 2 * EVENT_EDGE_WIDTH_TAU  # the periods' edges are smooth steps this wide
    longest = temporal.low_pnd_max_fraction
    durations: list[float] = []
    at = 0.0
    for a, b in stretches:
        a, b = max(a - margin, at), min(b + margin, 1.0)
        if b - a > longest:
            middle = 0.5 * (a + b)
            a, b = max(middle - 0.5 * longest, at), middle + 0.5 * longest
        durations += [a - at, b - a]
        at = b
    durations.append(max(1.0 - at, 0.0))
    durations += [0.0] * (n - len(durations))
    out: FloatArray = np.asarray(durations[:n], dtype=float)
    out /= out.sum()
    return out


def plan_leg(
    scenario: Scenario,
    index: int,
    previous: LegResult | None,
    t0_s: float,
    progress: Progress | None = None,
    all_radars: bool = False,
) -> LegResult:
    """Solve leg ``index`` from each initial guess and keep the best reference-scored success.

    The NLP models the radars of :func:`relevant_radars` (or all with ``all_radars``); every
    attempt is scored against all of them. Starts run ``solver.parallel_starts`` at a time; once
    one succeeds at the leg's lower-bound cost (straight at top speed, unseen) the rest are
    skipped.
    """
    boundary = leg_boundary(scenario, index, previous)
    indices = (
        list(range(len(scenario.radars))) if all_radars else relevant_radars(scenario, boundary)
    )
    radars = [scenario.radars[k] for k in indices]
    shape = LegShape.of(
        len(radars), scenario.solver, scenario.guidance, scenario.objective, scenario.temporal
    )
    transcription = transcription_for(shape)
    vehicle = scenario.vehicle
    offsets = lateral_offsets(scenario, boundary, indices) if scenario.solver.multistart else [0.0]
    straight = resample_polyline([boundary.start_km, boundary.end_km], vehicle.speed_max_km_s, t0_s)
    straight_metrics = score_track(straight, scenario)
    straight_cost = reference_cost(scenario, straight_metrics, straight)
    # What the aircraft flies when it flies the leg straight from its initial heading (after the
    # previous leg it may point elsewhere): the leg's status is judged against this, which it
    # can actually fly; the plain straight line is reported too.
    heading = LegTranscription.initial_heading_rad(boundary)
    flyable = (
        turn_then_straight(
            boundary.start_km,
            heading,
            boundary.end_km,
            vehicle.min_turn_radius_km,
            vehicle.speed_max_km_s,
            t0_s,
        )
        if heading is not None
        else straight
    )
    flyable_metrics = straight_metrics if flyable is straight else score_track(flyable, scenario)
    flyable_cost = reference_cost(scenario, flyable_metrics, flyable)
    floor = _lower_bound_cost(scenario, boundary)
    problem = LegProblem(
        boundary, vehicle, radars, scenario.objective, scenario.solver, scenario.temporal
    )
    Candidate = tuple[float, LegSolution, TrackSamples, FlightMetrics]

    # With temporal events, each start is first solved without them (the events' smooth switches
    # give IPOPT little to go on far from a low-observable path: from the plain guesses fig9's
    # legs into zones ended Infeasible_Problem_Detected), then with them from that solution.
    relaxed: LegTranscription | None = None
    if shape.temporal_events:
        relaxed = transcription_for(dataclasses.replace(shape, temporal_events=0))
    first = relaxed if relaxed is not None else transcription
    relaxed_problem = dataclasses.replace(problem, temporal=Temporal())

    def initial_guess(offset: float) -> Any:
        if offset != 0.0 or flyable is straight:
            return first.guess(boundary, offset)
        # The straight start, flown as the aircraft can from its initial heading.
        elapsed = flyable.t_s - flyable.t_s[0]
        return first.initial_point(
            boundary,
            north_km=flyable.north_km,
            east_km=flyable.east_km,
            tau=elapsed / elapsed[-1],
            theta=float(elapsed[-1]) * vehicle.speed_max_km_s / boundary.length_km,
        )

    def solve(offset: float) -> LegSolution:
        if relaxed is None:
            return transcription.solve(problem, initial_guess(offset))
        guess = initial_guess(offset)
        path = relaxed.solve(relaxed_problem, guess)
        if path.success:
            durations = low_pnd_cover(scenario, radars, sample_leg(relaxed, path, 0.0), shape)
            start = transcription.with_events(path.x, durations)
        else:
            start = transcription.with_events(guess)
        solution = transcription.solve(problem, start)
        solution.solve_time_s += path.solve_time_s
        return solution

    def attempt(offset: float) -> Candidate:
        solution = solve(offset)
        samples = sample_leg(transcription, solution, t0_s)
        metrics = score_track(samples, scenario)
        return reference_cost(scenario, metrics, samples), solution, samples, metrics

    candidates: list[tuple[float, Candidate]] = []
    width = max(1, min(scenario.solver.parallel_starts, len(offsets)))
    # All starts are queued at once, so a slow start does not hold a whole batch back; results
    # are taken in the order of the starts, and once one reaches the floor the rest are dropped:
    # the chosen plan does not depend on which thread finished first.
    with ThreadPoolExecutor(width) as pool:
        futures = [pool.submit(attempt, offset) for offset in offsets]
        try:
            for offset, future in zip(offsets, futures, strict=True):
                candidates.append((offset, future.result()))
                if progress:
                    progress(
                        PlanProgress(index, len(scenario.route) - 1, len(candidates), len(offsets))
                    )
                if any(c[1].success and c[0] <= floor * (1 + 1e-3) for _, c in candidates):
                    break  # nothing can beat this one
        finally:
            for future in futures:
                future.cancel()  # those not started yet
    attempts = [
        Attempt(offset, c[1].ipopt_status, c[1].iterations, c[1].solve_time_s, c[0])
        for offset, c in candidates
    ]
    successes = [c for _, c in candidates if c[1].success]
    best = min(successes, key=lambda c: c[0]) if successes else None
    chosen = best if best is not None else min((c for _, c in candidates), key=lambda c: c[0])
    cost, solution, samples, metrics = chosen
    omitted = [k for k in range(len(scenario.radars)) if k not in indices]
    if any(
        metrics.radars[k].closest_horizontal_km
        < scenario.radars[k].engagement_radius_km + OMITTED_RADAR_MARGIN_KM
        for k in omitted
    ):
        return plan_leg(scenario, index, previous, t0_s, progress, all_radars=True)
    status: LegStatus
    if best is None:
        status = "failed"
    elif cost > flyable_cost * (1 + 1e-9) and not shape.temporal_events:
        # (With temporal events the straight flight is no candidate: it ignores the signature
        # limits of the high-PND periods, which the optimised track keeps.)
        # The reference evaluator decides: the optimiser's best is worse than just flying the
        # leg (seen on fig9 leg 5, which starts inside a zone pointing at its radar: the spline
        # cannot turn as tightly as the minimum-radius arc does).
        status = "straight_line"
        cost, samples, metrics = flyable_cost, flyable, flyable_metrics
    else:
        status = "succeeded"
    return LegResult(
        index=index,
        status=status,
        ipopt_status=solution.ipopt_status,
        iterations=solution.iterations,
        solve_time_s=sum(a.solve_time_s for a in attempts),
        final_time_s=float(samples.t_s[-1] - samples.t_s[0]),
        cost=solution.cost,
        reference_cost=cost,
        straight_line_reference_cost=straight_cost,
        turn_then_straight_reference_cost=flyable_cost,
        samples=samples,
        metrics=metrics,
        attempts=attempts,
        modelled_radars=indices,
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
