"""Planning one leg: solve it from several starts, score every solve on the tables, choose."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property, partial

import numpy as np

from planner.detour import DetourReport, detour_report
from planner.leg.judging import LegReferences, ScoredFlight, judge
from planner.leg.problem import LegBoundary, LegProblem, LegShape
from planner.leg.results import Attempt, LegResult
from planner.leg.solver import LegSolution
from planner.leg.start_paths import WASTE_LIMIT, around_path, straightened_path, zone_free_path
from planner.leg.starts import StartStrategy, lateral_offsets, relevant_radars
from planner.leg.transcription import transcription_for
from planner.scenario import Scenario
from planner.track import TrackSamples
from planner.trajectory import LegTrajectory

#: A radar left out of a leg's NLP must stay this far (km) beyond its zone's edge, or the leg is
#: solved again with every radar. The optimiser's zone edge is a tanh 0.5 km wide, so at 5 km its
#: contribution is below e^-20.
OMITTED_RADAR_MARGIN_KM = 5.0

#: The straightened start's spline has this many times the scenario's pieces.
STRAIGHTENED_INTERVALS_FACTOR = 2

#: Two converged starts whose spline control points lie within this (km) and final times
#: within :data:`SAME_SOLVE_S` of each other are one optimum reached twice (a re-plan's warm
#: start and the bow on its side often are): only the first is repaired.
SAME_SOLVE_KM = 0.05
SAME_SOLVE_S = 0.5

#: Called after each start of a leg with (starts done, starts of the leg).
StartsDone = Callable[[int, int], None]


@dataclass(frozen=True)
class Candidate:
    """One start's solve, its trajectory and how it scores on the tables."""

    offset_km: float
    solution: LegSolution
    trajectory: LegTrajectory
    flight: ScoredFlight
    #: How the start was made: ``bowed`` (a lateral bow; 0 is the straight start),
    #: ``zone_free`` (the shortest zone-free flight), ``straightened`` (a chosen track with
    #: its wasted flight outside the zones cut out), ``previous`` (a re-plan's warm start) or
    #: ``around`` (a re-plan's flight around the new zones its chosen track entered).
    start: str = "bowed"

    @property
    def within_limits(self) -> bool:
        """Whether the flown samples keep speed within 1 % and turns within 2 % of the limits."""
        return self.flight.limits.holds()

    @property
    def preference(self) -> tuple[bool, float]:
        """Order of choice (larger is better): within its limits first, then the cheaper."""
        return self.within_limits, -self.flight.cost

    @property
    def attempt(self) -> Attempt:
        """The attempt as the plan records it."""
        s = self.solution
        return Attempt(
            self.offset_km, s.ipopt_status, s.iterations, s.solve_time_s, self.flight.cost,
            s.limit_rounds, self.start,
        )  # fmt: skip


def plan_leg(
    scenario: Scenario,
    index: int,
    boundary: LegBoundary,
    t0_s: float,
    starts_done: StartsDone | None = None,
    previous: TrackSamples | None = None,
    previous_alone: bool = True,
    straighten: bool = True,
    bows_around: list[int] | None = None,
) -> LegResult:
    """Solve leg ``index`` from each initial guess and keep the best reference-scored success.

    ``previous`` is a flight of the leg planned before (a re-plan's warm start: what is left of
    the plan in force): it is solved first and, where it converges and ``previous_alone``, the
    only start; otherwise the usual starts follow and the best is kept. ``straighten`` False
    leaves out the straightened retry of a wasteful track (a re-plan with a deadline: its finer
    spline is a shape of its own, and compiling one took 20 s in the middle of a flight).
    ``bows_around`` (indices of radars) bows the starts around those radars only, and with
    ``previous`` leaves out the straight start (the previous flight stands in for it).

    The NLP models the radars of :func:`relevant_radars`; every attempt is scored against all
    of them, and a leg whose chosen track came within :data:`OMITTED_RADAR_MARGIN_KM` of an
    omitted zone is solved again with every radar. Starts run ``solver.parallel_starts`` at a
    time; once one succeeds at the leg's lower-bound cost (straight at top speed, unseen) the
    rest are skipped.
    """
    references = LegReferences.of(scenario, boundary, t0_s)
    temporal = bool(scenario.temporal.enabled)
    indices = relevant_radars(scenario, boundary)
    every = list(range(len(scenario.radars)))
    while True:
        starts = _LegStarts(
            scenario, boundary, t0_s, indices, references, previous=previous,
            previous_alone=previous_alone, bows_around=bows_around,
        )  # fmt: skip
        candidates = starts.solve_all(starts_done)
        converged = [c for c in candidates if c.solution.success]
        chosen = min(converged or candidates, key=lambda c: c.flight.cost)
        # A repair only adds constraints: when even the unrepaired best loses to flying the leg
        # straight (judge), the leg flies that, and repairing would be time spent for nothing.
        loses = bool(converged) and judge(chosen.flight, references, temporal) == "straight_line"
        if converged and not loses:
            chosen, repaired = _choose_within_limits(converged, starts.repair)
            candidates = [repaired.get(id(c), c) for c in candidates]
            around = starts.around(chosen, bows_around) if bows_around is not None else None
            if around is not None:
                candidates.append(around)
                if around.solution.success and around.preference > chosen.preference:
                    chosen = around
        if indices == every or not _near_omitted(scenario, chosen, indices):
            break
        indices = every
    waste: DetourReport | None = None  # the chosen flight's, once measured
    if converged and not loses:
        waste = detour_report(chosen.flight.samples, scenario.radars)
        # A poor local optimum: flight outside the zones that the shortest zone-free path
        # between the same ends does not need. One more start, from the chosen track with those
        # pieces replaced by that path.
        wasteful = straighten and waste.worst_ratio > WASTE_LIMIT
        retry = starts.straightened(chosen, waste) if wasteful else None
        if retry is not None:
            candidates.append(retry)
            if retry.solution.success and retry.preference > chosen.preference:
                chosen, waste = retry, None
    status = judge(chosen.flight if converged else None, references, temporal)
    flown, trajectory = chosen.flight, chosen.trajectory
    if status == "straight_line":
        flown = references.flyable
        trajectory = LegTrajectory.through_samples(flown.samples)
    detour = (
        waste
        if waste is not None and flown is chosen.flight
        else detour_report(flown.samples, scenario.radars)
    )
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
        detour=detour,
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
    tried: list[Candidate] = []
    for candidate in sorted(converged, key=lambda c: c.flight.cost):
        if best is not None and best.within_limits and best.flight.cost <= candidate.flight.cost:
            break
        if any(_same_solve(candidate, other) for other in tried):
            continue  # its repair would be the other's, solved again (seen: 0.75 s of 2 s)
        tried.append(candidate)
        fixed = repair(candidate)
        repaired[id(candidate)] = fixed
        if best is None or fixed.preference > best.preference:
            best = fixed
    assert best is not None  # converged is not empty
    return best, repaired


def _same_solve(a: Candidate, b: Candidate) -> bool:
    """Whether two starts converged to the same solve (control points within SAME_SOLVE_KM)."""
    sa, sb = a.solution, b.solution
    return (
        sa.coefficients_north.shape == sb.coefficients_north.shape
        and abs(sa.final_time_s - sb.final_time_s) <= SAME_SOLVE_S
        and float(np.max(np.abs(sa.coefficients_north - sb.coefficients_north))) <= SAME_SOLVE_KM
        and float(np.max(np.abs(sa.coefficients_east - sb.coefficients_east))) <= SAME_SOLVE_KM
    )


def _near_omitted(scenario: Scenario, chosen: Candidate, modelled: list[int]) -> bool:
    """Whether the chosen track came near the zone of a radar the NLP left out."""
    return any(
        chosen.flight.metrics.radars[k].closest_horizontal_km
        < radar.engagement_radius_km + OMITTED_RADAR_MARGIN_KM
        for k, radar in enumerate(scenario.radars)
        if k not in modelled
    )


class _LegStarts:
    """The starts of one leg with one set of modelled radars: solve, repair, straighten.

    ``intervals`` overrides the scenario's spline pieces (the straightened start uses twice as
    many: a 14-coefficient spline over a 150 km leg cannot fly a 5 km-radius turn onto a nose-in
    entry, and loops wide instead).
    """

    def __init__(
        self,
        scenario: Scenario,
        boundary: LegBoundary,
        t0_s: float,
        indices: list[int],
        references: LegReferences,
        intervals: int | None = None,
        previous: TrackSamples | None = None,
        previous_alone: bool = True,
        bows_around: list[int] | None = None,
    ) -> None:
        self.scenario, self.boundary, self.t0_s = scenario, boundary, t0_s
        self.indices, self.references, self.previous = indices, references, previous
        self.previous_alone = previous_alone
        radars = [scenario.radars[k] for k in indices]
        solver = scenario.solver
        if intervals is not None:
            solver = solver.model_copy(update={"intervals": intervals})
        shape = LegShape.of(
            len(radars), solver, scenario.guidance, scenario.objective, scenario.temporal
        )
        self.transcription = transcription_for(shape)
        problem = LegProblem(
            boundary, scenario.vehicle, radars, scenario.objective, solver, scenario.temporal
        )
        self.strategy = StartStrategy(
            scenario,
            problem,
            self.transcription,
            references.flyable.samples if references.flyable_differs else None,
        )
        bowed = indices if bows_around is None else bows_around
        self.offsets = (
            lateral_offsets(scenario, boundary, bowed) if scenario.solver.multistart else [0.0]
        )
        if bows_around is not None and previous is not None:
            # Around a new zone the straight start ends where the warm start does, through the
            # zone: in 30 fig9 pop-up re-plans it was never chosen, and without it the re-plans
            # solved in 0.56 s median, 0.97-1.01 s p95 in two runs (0.74, 1.12 with it), at the
            # same exposures.
            self.offsets = [o for o in self.offsets if o != 0.0]

    @cached_property
    def zone_free(self) -> TrackSamples | None:
        """The first start: the shortest zone-free flight, where the straight line crosses a zone.

        It usually converges at the unseen floor, which ends the starts (fig7: 25 iterations,
        against 71 for the straight start into a poor optimum). Built only when the starts are
        solved (not for the straightened retry's finer spline, which never uses it).
        """
        if self.references.unseen_floor_cost is None or not self.scenario.solver.multistart:
            return None
        return zone_free_path(self.scenario, self.boundary, self.t0_s)

    def candidate(self, offset_km: float, solution: LegSolution, start: str = "bowed") -> Candidate:
        """Score one solve on the reference evaluator."""
        trajectory = self.transcription.trajectory(solution, self.t0_s)
        return Candidate(
            offset_km, solution, trajectory, ScoredFlight.of(trajectory.sample(), self.scenario),
            start,
        )  # fmt: skip

    def repair(self, unrepaired: Candidate) -> Candidate:
        """Return the candidate re-solved where its flown samples break a limit (or itself)."""
        solution = self.strategy.repair(unrepaired.solution)
        if solution is unrepaired.solution:
            return unrepaired
        return self.candidate(unrepaired.offset_km, solution, unrepaired.start)

    def around(self, chosen: Candidate, radars: list[int]) -> Candidate | None:
        """One more start where ``chosen`` enters the zone of one of ``radars`` (new zones).

        The start is the shortest flight around every zone neither end lies in. The bows
        beside a new zone usually find the way round, but not always: of 36 fig9 re-plans
        around one pop-up (handovers 908.5-909.5 s, the start moved by up to 30 m), one bow
        converged through the zone (109 expected detections of 142 left), and in a test run
        the re-plan kept 98 % of them. None where ``chosen`` keeps out of those zones, or no
        zone neither end lies in is entered.
        """
        path = around_path(self.scenario, self.boundary, chosen.flight.metrics, radars, self.t0_s)
        if path is None:
            return None
        retry = self.candidate(0.0, self.strategy.solve_path(path), "around")
        return self.repair(retry) if retry.solution.success else retry

    def straightened(self, chosen: Candidate, detour: DetourReport) -> Candidate | None:
        """One more start: ``chosen`` with its wasteful zone-free pieces made shortest."""
        path = straightened_path(self.scenario, chosen.flight.samples, detour)
        if path is None:
            return None
        finer = _LegStarts(
            self.scenario, self.boundary, self.t0_s, self.indices, self.references,
            intervals=STRAIGHTENED_INTERVALS_FACTOR * self.scenario.solver.intervals,
        )  # fmt: skip
        retry = finer.candidate(0.0, finer.strategy.solve_path(path), "straightened")
        return finer.repair(retry) if retry.solution.success else retry

    def solve_all(self, starts_done: StartsDone | None) -> list[Candidate]:
        """Solve the leg from every start (in threads), in start order, until one reaches the floor.

        A previous flight (a re-plan's warm start) is solved first and, where it converges,
        alone (with ``previous_alone`` False: queued first beside the bows, and no zone-free
        start, the previous flight being the better guess). The zone-free start, where there is
        one and no previous flight, is solved next and alone: it usually
        reaches the floor, and a bow solved beside it would hold the leg until it ended. The bows
        are then queued at once, so a slow start does not hold a whole batch back; results are
        taken in the order of the starts, and once one reaches the floor the rest are dropped:
        the chosen plan does not depend on which thread finished first.
        """
        candidates: list[Candidate] = []
        total = len(self.offsets) + (self.previous is not None)

        def done(candidate: Candidate) -> bool:
            candidates.append(candidate)
            if starts_done:
                starts_done(len(candidates), total)
            return candidate.solution.success and self.references.reaches_floor(
                candidate.flight.cost
            )

        def from_previous() -> Candidate:
            assert self.previous is not None
            return self.candidate(0.0, self.strategy.solve_path(self.previous), "previous")

        jobs: list[Callable[[], Candidate]] = []
        if self.previous is not None and self.previous_alone:
            warm = from_previous()
            if done(warm) or warm.solution.success:
                return candidates
        elif self.previous is not None:
            jobs.append(from_previous)  # beside the bows: they run in any case
        if self.previous is None:
            total += self.zone_free is not None
            if self.zone_free is not None and done(
                self.candidate(0.0, self.strategy.solve_path(self.zone_free), "zone_free")
            ):
                return candidates

        def attempt(offset_km: float) -> Candidate:
            return self.candidate(offset_km, self.strategy.solve(offset_km))

        jobs += [partial(attempt, offset) for offset in self.offsets]
        width = max(1, min(self.scenario.solver.parallel_starts, len(jobs)))
        with ThreadPoolExecutor(width) as pool:
            futures = [pool.submit(job) for job in jobs]
            try:
                for future in futures:
                    if done(future.result()):
                        break  # nothing can beat this one
            finally:
                for future in futures:
                    future.cancel()  # those not started yet
        return candidates
