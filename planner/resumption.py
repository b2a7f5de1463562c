"""A re-plan's warm start from the plan in force's own solves: a plan document's solver state.

A plan document keeps each flown solve's primal-dual point (:class:`~planner.document.
SolveStateDocument`). Where a re-planned leg's NLP is that solve's (the same shape and radars,
ends that moved no farther than a leg's end may lie from its point), :func:`resume` re-solves it
from there, rescaled to the new ends, instead of from a spline fitted to its old track. The
bench's R2 moved 0.42 km: W3 -> T3 from the fit took 45 iterations (2.4x the bench's warm
re-solve from the solution), from its solve 0 (README: Re-planning).
"""

from __future__ import annotations

import math

import numpy as np

from planner.document import LegDocument
from planner.leg.planning import resolve_leg
from planner.leg.problem import LegBoundary
from planner.leg.results import LegResult
from planner.leg.solver import LegSolution
from planner.leg.starts import relevant_radars
from planner.scenario import Scenario

#: How a resumed leg's attempt is named (:class:`planner.leg.results.Attempt`).
RESUMED_START = "previous_solve"


def document_solution(leg: LegDocument) -> LegSolution | None:
    """Return the solve a leg document keeps (None without one: not flown as solved, or older)."""
    state, trajectory = leg.solve_state, leg.trajectory
    if state is None or trajectory is None:
        return None
    return LegSolution(
        success=True,
        ipopt_status=leg.ipopt_status,
        iterations=leg.iterations,
        solve_time_s=leg.solve_time_s,
        cost=leg.cost,
        final_time_s=trajectory.final_time_s,
        coefficients_north=np.asarray(trajectory.coefficients_north_km),
        coefficients_east=np.asarray(trajectory.coefficients_east_km),
        event_times_s=np.asarray(leg.event_times_s) - trajectory.start_time_s,
        x=np.asarray(state.x),
        lam_g=np.asarray(state.lam_g),
        lam_x=np.asarray(state.lam_x),
        start_km=state.start_km,
        end_km=state.end_km,
        limit_rounds=state.limit_rounds,
        added_limit_tau=tuple(state.added_limit_tau),
    )


def resume(
    scenario: Scenario, index: int, old: LegDocument, boundary: LegBoundary, t0_s: float,
    reach_km: float,
) -> LegResult | None:  # fmt: skip
    """Re-solve leg ``index`` warm from ``old``'s solve, or return None where that is not its NLP.

    Its NLP must model the radars ``old``'s did (by name, in the same slots), and its ends lie
    within ``reach_km`` of the solve's (so the rescaled solve is a nearly feasible start of the
    same flight). The re-solve is repaired, scored and judged as
    :func:`planner.leg.planning.resolve_leg` does (None where it fails any of that).
    """
    state, solution = old.solve_state, document_solution(old)
    if state is None or solution is None:
        return None
    if (
        math.dist(state.start_km, boundary.start_km) > reach_km
        or math.dist(state.end_km, boundary.end_km) > reach_km
    ):
        return None
    modelled = relevant_radars(scenario, boundary)
    if [scenario.radars[k].name for k in modelled] != state.radar_names:
        return None
    return resolve_leg(scenario, index, solution, modelled, boundary, t0_s, RESUMED_START)
