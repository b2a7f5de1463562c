"""Planning one leg: solve it from several starts, score every solve on the tables, choose.

The starts are :mod:`planner.leg.multistart`, the order they are solved in
:mod:`planner.leg.start_order`, the choice among them :mod:`planner.leg.candidates`; here
:func:`plan_leg` puts them in order: solve, choose within the limits, the start around new
zones, the radars left out, the straightened retry, the judgement against flying straight.
"""

from __future__ import annotations

from collections.abc import Sequence

from planner.detour import DetourReport, detour_report
from planner.leg.candidates import Candidate, choose_within_limits
from planner.leg.judging import LegReferences, ScoredFlight, judge
from planner.leg.multistart import LegStarts
from planner.leg.problem import LegBoundary
from planner.leg.results import Attempt, LegResult, LegStatus
from planner.leg.solver import LegSolution
from planner.leg.start_order import StartsDone, solve_in_start_order
from planner.leg.start_paths import WASTE_LIMIT
from planner.leg.starts import relevant_radars
from planner.scenario import Scenario
from planner.track import TrackSamples
from planner.trajectory import LegTrajectory

#: A radar left out of a leg's NLP must stay this far (km) beyond its zone's edge, or the leg is
#: solved again with every radar. The optimiser's zone edge is a tanh 0.5 km wide, so at 5 km its
#: contribution is below e^-20.
OMITTED_RADAR_MARGIN_KM = 5.0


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
    straight_is_option: bool = True,
) -> LegResult:
    """Solve leg ``index`` from each initial guess and keep the best reference-scored success.

    ``previous`` is a flight of the leg planned before (a re-plan's warm start: what is left of
    the plan in force): it is solved first and, where it converges and ``previous_alone``, the
    only start; otherwise the usual starts follow and the best is kept. ``straighten`` False
    leaves out the straightened retry of a wasteful track (a re-plan with a deadline: its finer
    spline is a shape of its own, and compiling one took 20 s in the middle of a flight).
    ``bows_around`` (indices of radars) bows the starts around those radars only, and with
    ``previous`` leaves out the straight start (the previous flight stands in for it).
    ``straight_is_option`` False: the leg is never judged to fly straight (a re-planned leg
    joining the kept leg after it: a straight flight ends heading wherever it comes from, so it
    joins nothing, and the re-planned remainder as a whole is judged against the plan in force).

    The NLP models the radars of :func:`relevant_radars`; every attempt is scored against all
    of them, and a leg whose chosen track came within :data:`OMITTED_RADAR_MARGIN_KM` of an
    omitted zone is solved again with every radar. Starts run ``solver.parallel_starts`` at a
    time; once one succeeds at the leg's lower-bound cost (straight at top speed, unseen) the
    rest are skipped.
    """
    references = LegReferences.of(scenario, boundary, t0_s)
    # With temporal events the straight flight ignores the signature limits: no option either.
    straight_is_option = straight_is_option and not scenario.temporal.enabled
    indices = relevant_radars(scenario, boundary)
    every = list(range(len(scenario.radars)))
    while True:
        starts = LegStarts(
            scenario, boundary, t0_s, indices, references, previous=previous,
            previous_alone=previous_alone, bows_around=bows_around,
        )  # fmt: skip
        candidates = solve_in_start_order(starts, starts_done)
        converged = [c for c in candidates if c.solution.success]
        chosen = min(converged or candidates, key=lambda c: c.flight.cost)
        # A repair only adds constraints: when even the unrepaired best loses to flying the leg
        # straight (judge), the leg flies that, and repairing would be time spent for nothing.
        loses = (
            bool(converged)
            and judge(chosen.flight, references, straight_is_option) == "straight_line"
        )
        if converged and not loses:
            chosen, repaired = choose_within_limits(converged, starts.repair)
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
        path = starts.straightened_path(chosen, waste) if wasteful else None
        # First on the finer spline's own limit points, then, where that loses, on the
        # scenario's (of 90 seeded random missions, one retry lost on the fine points, 73.6k
        # against the chosen 72.9k, and won on the scenario's, 71.6k).
        for fine_limits in (True, False):
            if path is None:
                break
            retry = starts.straightened(path, fine_limits)
            candidates.append(retry)
            if retry.solution.success and retry.preference > chosen.preference:
                chosen, waste = retry, None
                break
    status = judge(chosen.flight if converged else None, references, straight_is_option)
    flown, trajectory = chosen.flight, chosen.trajectory
    if status == "straight_line":
        flown = references.flyable
        trajectory = LegTrajectory.through_samples(flown.samples)
    detour = (
        waste
        if waste is not None and flown is chosen.flight
        else detour_report(flown.samples, scenario.radars)
    )
    return _result(
        index, status, chosen, flown, trajectory, references,
        [c.attempt for c in candidates], indices, detour,
    )  # fmt: skip


def resolve_leg(
    scenario: Scenario, index: int, solution: LegSolution, modelled: list[int],
    boundary: LegBoundary, t0_s: float, start: str, attempts: Sequence[Attempt] = (),
    straight_is_option: bool = True,
) -> LegResult | None:  # fmt: skip
    """Solve leg ``index`` under ``scenario``'s bounds, warm from a primal-dual ``solution``.

    ``solution`` is a converged solve of this leg's NLP (modelling the radars ``modelled``)
    under other bounds or parameters: a re-plan's join made exact, or the plan in force's solve
    after a radar moved (:mod:`planner.replanning`). The re-solve starts where it ended, so
    IPOPT only moves it as far as the change needs (fig9 re-plans' joins: 16-34 iterations).
    It is repaired, scored and judged like any start, and recorded after ``attempts`` as one
    more attempt named ``start``. None where ``solution`` is not of this NLP's shape, or the
    re-solve does not converge, breaks a limit on the samples, or loses to the straight
    flight (where that is an option, as in :func:`plan_leg`): the caller plans the leg
    otherwise.
    """
    if not solution.success:
        return None
    references = LegReferences.of(scenario, boundary, t0_s)
    starts = LegStarts(scenario, boundary, t0_s, modelled, references)
    if not starts.strategy.fits(solution):
        return None
    candidate = starts.resolved(solution, start)
    if not candidate.solution.success:
        return None
    candidate = starts.repair(candidate)
    straight_is_option = straight_is_option and not scenario.temporal.enabled
    status = judge(candidate.flight, references, straight_is_option)
    if status != "succeeded" or not candidate.within_limits:
        return None
    return _result(
        index, status, candidate, candidate.flight, candidate.trajectory, references,
        [*attempts, candidate.attempt], modelled,
        detour_report(candidate.flight.samples, scenario.radars),
    )  # fmt: skip


def _result(
    index: int, status: LegStatus, chosen: Candidate, flown: ScoredFlight,
    trajectory: LegTrajectory, references: LegReferences, attempts: list[Attempt],
    modelled: list[int], detour: DetourReport,
) -> LegResult:  # fmt: skip
    """Return the leg's result: ``chosen``'s solve, ``flown``'s samples (the same, or straight)."""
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
        modelled_radars=modelled,
        solution=chosen.solution,
        detour=detour,
    )


def _near_omitted(scenario: Scenario, chosen: Candidate, modelled: list[int]) -> bool:
    """Whether the chosen track came near the zone of a radar the NLP left out."""
    return any(
        chosen.flight.metrics.radars[k].closest_horizontal_km
        < radar.engagement_radius_km + OMITTED_RADAR_MARGIN_KM
        for k, radar in enumerate(scenario.radars)
        if k not in modelled
    )
