"""Limits that hold on the flown samples: check a solve every half second, add points, re-solve.

The NLP bounds speed and curvature at its fixed limit points (100 per leg: one every 15 s on a
long leg); a turn that lasts less than that can overshoot between them (seen: a 150-degree
reversal flown 19 % tighter than the minimum radius). A converged solve is checked on a grid
at most :data:`CHECK_SPACING_S` apart; the worst separate breaches become limit points of a
re-solve from the solution, in the same shape with ``solver.added_limit_points`` slots for them
(:data:`planner.leg.nlp.Row.ADDED_SPEED`), for at most ``solver.limit_rounds`` rounds.

The starts are solved without the slots (unbounded rows still change IPOPT's path: on fig9 the
16 starts took 1,350 iterations with them and 2 ended infeasible, 1,029 and none without), and
only the candidates a leg may choose are repaired (:func:`planner.leg.planning.plan_leg`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from planner.arrays import FloatArray
from planner.leg.problem import LegProblem
from planner.leg.solver import LegSolution
from planner.leg.transcription import LegTranscription, transcription_for
from planner.limits import limit_breaches

#: Spacing (s) of the check: half the evaluator's 1 s, so a peak between 1 s samples is seen.
CHECK_SPACING_S = 0.5

#: Where limit points go around each breach (s from its peak). A point at the peak alone lets
#: the re-solve slide the excess to between it and the next point: a fig9 re-plan's approach
#: turn to W2 (points 14 s apart) was 20 % over, 2.3 % after the 3 rounds, and took 4-7 to come
#: within 1 %; with points 2 s either side as well, 3 rounds left 0.3 %.
BREACH_SPREAD_S = (0.0, -2.0, 2.0)


def breach_tau(
    transcription: LegTranscription, solution: LegSolution, problem: LegProblem, most: int
) -> FloatArray:
    """Return tau of limit points around the worst breaches of the solved leg's limits.

    Each breach gets :data:`BREACH_SPREAD_S` points (at most ``most`` in all: peaks first).
    """
    if most <= 0:
        return np.zeros(0)
    final_time = solution.final_time_s
    steps = max(2, math.ceil(final_time / CHECK_SPACING_S) + 1)
    tau = np.linspace(0.0, 1.0, steps)
    state = transcription.trajectory(solution, 0.0).eval(tau * final_time)
    breaches = max(1, most // len(BREACH_SPREAD_S))
    found = limit_breaches(state.speed_km_s, state.curvature_per_km, problem.vehicle, breaches)
    # The first point is fixed by the previous leg (position, heading, speed): not repairable.
    peaks = tau[found[found > 0]] if found.size else np.zeros(0)
    points = [
        float(min(peak + spread_s / final_time, 1.0))
        for spread_s in BREACH_SPREAD_S
        for peak in peaks
        if peak + spread_s / final_time > 0.0
    ]
    out: FloatArray = np.array(sorted(set(points[:most])))
    return out


def repairing_transcription(transcription: LegTranscription, slots: int) -> LegTranscription:
    """Return the transcription of ``transcription``'s shape with ``slots`` added limit points."""
    return transcription_for(dataclasses.replace(transcription.shape, added_limit_points=slots))


def repair_limits(
    transcription: LegTranscription, problem: LegProblem, solution: LegSolution
) -> LegSolution:
    """Re-solve a converged leg with limit points where its flown samples break a limit.

    Returns ``solution`` itself when nothing is broken (or repairs are off); otherwise the last
    converged repair (its ``limit_rounds`` and ``added_limit_tau`` say what was added), with
    ``solve_time_s`` and ``iterations`` counting the original solve and every round. A round
    that does not converge ends the repair and the previous solve is kept: its breaches are
    reported by the leg's limit margins, never hidden.
    """
    slots = problem.solver.added_limit_points
    if not solution.success or not slots or not problem.solver.limit_rounds:
        return solution
    repairer = repairing_transcription(transcription, slots)
    # A re-solve of a repaired leg (StartStrategy.resolve) is in the repairer's shape already,
    # with its points: more are added to those.
    source = repairer if solution.added_limit_tau else transcription
    problem = dataclasses.replace(problem, added_limit_tau=solution.added_limit_tau)
    tau = breach_tau(repairer, solution, problem, slots - len(problem.added_limit_tau))
    if not tau.size:
        return solution
    best, spent_s, iterations = solution, solution.solve_time_s, solution.iterations
    # With ``solver.warm_repair`` each round starts from the last one's primal-dual point (the
    # new slots' multipliers at 0), else from its primal point alone.
    warm = (
        dataclasses.replace(
            solution, lam_g=repairer.leg_nlp.multipliers_from(source.leg_nlp, solution.lam_g)
        )
        if problem.solver.warm_repair
        else None
    )
    for round_no in range(problem.solver.limit_rounds):
        problem = dataclasses.replace(
            problem, added_limit_tau=problem.added_limit_tau + tuple(float(t) for t in tau)
        )
        again = repairer.solve(problem, best.x, warm)
        spent_s += again.solve_time_s
        iterations += again.iterations
        if not again.success:
            break
        best = dataclasses.replace(
            again,
            limit_rounds=solution.limit_rounds + round_no + 1,
            added_limit_tau=problem.added_limit_tau,
        )
        if warm is not None:
            warm = best
        tau = breach_tau(repairer, best, problem, slots - len(problem.added_limit_tau))
        if not tau.size:
            break
    return dataclasses.replace(best, solve_time_s=spent_s, iterations=iterations)
