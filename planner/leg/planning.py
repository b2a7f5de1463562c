"""Planning one leg: solve it from several starts, score every solve on the tables, choose."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

from planner.leg.judging import LegReferences, ScoredFlight, judge
from planner.leg.problem import LegBoundary, LegProblem, LegShape
from planner.leg.results import Attempt, LegResult
from planner.leg.solver import LegSolution
from planner.leg.starts import StartStrategy, lateral_offsets, relevant_radars
from planner.leg.transcription import transcription_for
from planner.scenario import Scenario
from planner.trajectory import LegTrajectory

#: A radar left out of a leg's NLP must stay this far (km) beyond its zone's edge, or the leg is
#: solved again with every radar. The optimiser's zone edge is a tanh 0.5 km wide, so at 5 km its
#: contribution is below e^-20.
OMITTED_RADAR_MARGIN_KM = 5.0

#: Called after each start of a leg with (starts done, starts of the leg).
StartsDone = Callable[[int, int], None]


@dataclass(frozen=True)
class Candidate:
    """One start's solve, its trajectory and how it scores on the tables."""

    offset_km: float
    solution: LegSolution
    trajectory: LegTrajectory
    flight: ScoredFlight

    @property
    def within_limits(self) -> bool:
        """Whether the flown samples keep speed within 1 % and turns within 2 % of the limits."""
        return self.flight.limits.holds()

    @property
    def attempt(self) -> Attempt:
        """The attempt as the plan records it."""
        s = self.solution
        return Attempt(
            self.offset_km, s.ipopt_status, s.iterations, s.solve_time_s, self.flight.cost,
            s.limit_rounds,
        )  # fmt: skip


def plan_leg(
    scenario: Scenario,
    index: int,
    boundary: LegBoundary,
    t0_s: float,
    starts_done: StartsDone | None = None,
) -> LegResult:
    """Solve leg ``index`` from each initial guess and keep the best reference-scored success.

    The NLP models the radars of :func:`relevant_radars`; every attempt is scored against all
    of them, and a leg whose chosen track came within :data:`OMITTED_RADAR_MARGIN_KM` of an
    omitted zone is solved again with every radar. Starts run ``solver.parallel_starts`` at a
    time; once one succeeds at the leg's lower-bound cost (straight at top speed, unseen) the
    rest are skipped.
    """
    references = LegReferences.of(scenario, boundary, t0_s)
    indices = relevant_radars(scenario, boundary)
    every = list(range(len(scenario.radars)))
    while True:
        candidates, repair = _solve_starts(
            scenario, boundary, t0_s, indices, references, starts_done
        )
        converged = [c for c in candidates if c.solution.success]
        chosen = min(candidates, key=lambda c: c.flight.cost)
        if converged:
            chosen, repaired = _choose_within_limits(converged, repair)
            candidates = [repaired.get(id(c), c) for c in candidates]
        if indices == every or not _near_omitted(scenario, chosen, indices):
            break
        indices = every
    status = judge(
        chosen.flight if converged else None, references, bool(scenario.temporal.enabled)
    )
    flown, trajectory = chosen.flight, chosen.trajectory
    if status == "straight_line":
        flown = references.flyable
        trajectory = LegTrajectory.through_samples(flown.samples)
    attempts = [c.attempt for c in candidates]
    return LegResult(
        index=index,
        status=status,
        ipopt_status=chosen.solution.ipopt_status,
        iterations=chosen.solution.iterations,
        solve_time_s=sum(a.solve_time_s for a in attempts),
        final_time_s=float(flown.samples.t_s[-1] - flown.samples.t_s[0]),
        cost=chosen.solution.cost,
        reference_cost=flown.cost,
        straight_line_reference_cost=references.straight.cost,
        turn_then_straight_reference_cost=references.flyable.cost,
        samples=flown.samples,
        metrics=flown.metrics,
        trajectory=trajectory,
        attempts=attempts,
        modelled_radars=indices,
        solution=chosen.solution,
    )


def _choose_within_limits(
    converged: list[Candidate], repair: Callable[[Candidate], Candidate]
) -> tuple[Candidate, dict[int, Candidate]]:
    """Return the cheapest converged candidate whose limits hold on the flown samples.

    Candidates are repaired cheapest first (:func:`planner.leg.refinement.repair_limits`: a
    no-op for one within its limits); a repair only adds constraints, so once the best repaired
    cost is below the next candidate's unrepaired cost, nothing later can beat it. A repaired
    candidate beats one whose repair failed, whatever their costs. Returns the choice and the
    repaired candidates by the ``id`` of the originals.
    """
    repaired: dict[int, Candidate] = {}
    best: Candidate | None = None
    for candidate in sorted(converged, key=lambda c: c.flight.cost):
        if best is not None and best.within_limits and best.flight.cost <= candidate.flight.cost:
            break
        fixed = repair(candidate)
        repaired[id(candidate)] = fixed
        if best is None or (fixed.within_limits, -fixed.flight.cost) > (
            best.within_limits,
            -best.flight.cost,
        ):
            best = fixed
    assert best is not None  # converged is not empty
    return best, repaired


def _near_omitted(scenario: Scenario, chosen: Candidate, modelled: list[int]) -> bool:
    """Whether the chosen track came near the zone of a radar the NLP left out."""
    return any(
        chosen.flight.metrics.radars[k].closest_horizontal_km
        < radar.engagement_radius_km + OMITTED_RADAR_MARGIN_KM
        for k, radar in enumerate(scenario.radars)
        if k not in modelled
    )


def _solve_starts(
    scenario: Scenario,
    boundary: LegBoundary,
    t0_s: float,
    indices: list[int],
    references: LegReferences,
    starts_done: StartsDone | None,
) -> tuple[list[Candidate], Callable[[Candidate], Candidate]]:
    """Solve the leg from every start (in threads), in start order, until one reaches the floor.

    All starts are queued at once, so a slow start does not hold a whole batch back; results are
    taken in the order of the starts, and once one reaches the floor the rest are dropped: the
    chosen plan does not depend on which thread finished first. Also returns how to repair a
    candidate's limits (:func:`planner.leg.refinement.repair_limits`).
    """
    radars = [scenario.radars[k] for k in indices]
    shape = LegShape.of(
        len(radars), scenario.solver, scenario.guidance, scenario.objective, scenario.temporal
    )
    transcription = transcription_for(shape)
    problem = LegProblem(
        boundary, scenario.vehicle, radars, scenario.objective, scenario.solver, scenario.temporal
    )
    strategy = StartStrategy(
        scenario,
        problem,
        transcription,
        references.flyable.samples if references.flyable_differs else None,
    )
    offsets = lateral_offsets(scenario, boundary, indices) if scenario.solver.multistart else [0.0]

    def candidate(offset_km: float, solution: LegSolution) -> Candidate:
        trajectory = transcription.trajectory(solution, t0_s)
        return Candidate(
            offset_km, solution, trajectory, ScoredFlight.of(trajectory.sample(), scenario)
        )

    def attempt(offset_km: float) -> Candidate:
        return candidate(offset_km, strategy.solve(offset_km))

    def repair(unrepaired: Candidate) -> Candidate:
        solution = strategy.repair(unrepaired.solution)
        if solution is unrepaired.solution:
            return unrepaired
        return candidate(unrepaired.offset_km, solution)

    candidates: list[Candidate] = []
    width = max(1, min(scenario.solver.parallel_starts, len(offsets)))
    with ThreadPoolExecutor(width) as pool:
        futures = [pool.submit(attempt, offset) for offset in offsets]
        try:
            for future in futures:
                candidates.append(future.result())
                if starts_done:
                    starts_done(len(candidates), len(offsets))
                if any(c.solution.success and references.reaches_floor(c.flight.cost)
                       for c in candidates):  # fmt: skip
                    break  # nothing can beat this one
        finally:
            for future in futures:
                future.cancel()  # those not started yet
    return candidates, repair
