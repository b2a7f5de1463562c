"""One leg's starts: each solved and scored, their repairs, the extra starts.

:class:`LegStarts` holds one leg with one set of modelled radars: its transcription, its start
strategy and its bows; it solves and scores one start (:meth:`LegStarts.candidate`), repairs a
solve that breaks a limit between the limit points, and makes the starts that follow a choice
(around the new zones a re-plan's track entered, the straightened track). The order the starts
run in is :mod:`planner.leg.start_order`.
"""

from __future__ import annotations

from functools import cached_property

from planner.detour import DetourReport
from planner.leg.candidates import Candidate
from planner.leg.judging import LegReferences, ScoredFlight
from planner.leg.problem import LegBoundary, LegProblem, LegShape
from planner.leg.solver import LegSolution
from planner.leg.start_paths import around_path, straightened_path, zone_free_path
from planner.leg.starts import StartStrategy, lateral_offsets
from planner.leg.transcription import transcription_for
from planner.scenario import Scenario
from planner.track import TrackSamples

#: The straightened start's spline has this many times the scenario's pieces (and, first, as
#: many times its limit points: :meth:`LegStarts.straightened`).
STRAIGHTENED_INTERVALS_FACTOR = 2


class LegStarts:
    """The starts of one leg with one set of modelled radars: solve one, repair, straighten.

    ``intervals`` overrides the scenario's spline pieces (the straightened start uses twice as
    many: a 14-coefficient spline over a 150 km leg cannot fly a 5 km-radius turn onto a nose-in
    entry, and loops wide instead), ``constraint_points`` its limit points.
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
        constraint_points: int | None = None,
        previous_alone: bool = True,
        bows_around: list[int] | None = None,
    ) -> None:
        self.scenario, self.boundary, self.t0_s = scenario, boundary, t0_s
        self.indices, self.references, self.previous = indices, references, previous
        self.previous_alone = previous_alone
        radars = [scenario.radars[k] for k in indices]
        solver = scenario.solver
        grid = {"intervals": intervals, "constraint_points": constraint_points}
        if update := {k: v for k, v in grid.items() if v is not None}:
            solver = solver.model_copy(update=update)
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

    def resolved(self, solution: LegSolution, start: str) -> Candidate:
        """Solve the leg again warm from ``solution`` (a solve of this leg under other bounds)."""
        return self.candidate(0.0, self.strategy.resolve(solution), start)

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

    def straightened_path(self, chosen: Candidate, detour: DetourReport) -> TrackSamples | None:
        """Return ``chosen``'s track with its wasteful zone-free pieces made shortest, or None."""
        return straightened_path(self.scenario, chosen.flight.samples, detour)

    def straightened(self, path: TrackSamples, fine_limits: bool = True) -> Candidate:
        """One more start: a :meth:`straightened_path`, solved on a finer spline.

        Solved with twice the spline pieces and, with ``fine_limits``, twice the limit points
        too, so each piece keeps the scenario's points (10 a piece). With the scenario's 100
        points on 20 pieces, fig9's T1 -> W2 retry turned 6 % too tight between points 4.7 s
        apart, and its repair slid the excess from point to point: three rounds, 131 of the
        retry's 190 iterations. On 200 points it converged within the limits in 52 iterations,
        and the plan costs less (425.9k against 428.5k).
        """
        solver = self.scenario.solver
        finer = LegStarts(
            self.scenario, self.boundary, self.t0_s, self.indices, self.references,
            intervals=STRAIGHTENED_INTERVALS_FACTOR * solver.intervals,
            constraint_points=(
                STRAIGHTENED_INTERVALS_FACTOR * solver.constraint_points if fine_limits else None
            ),
        )  # fmt: skip
        retry = finer.candidate(0.0, finer.strategy.solve_path(path), "straightened")
        return finer.repair(retry) if retry.solution.success else retry
