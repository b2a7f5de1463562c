"""One start's solve scored on the tables, and the choice among a leg's converged starts.

:class:`Candidate` is a solve with its trajectory and its reference score;
:func:`choose_within_limits` takes the cheapest whose flown samples keep the limits, repairing
as few as it must; :func:`same_solve` tells one optimum reached from two starts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planner.leg.judging import ScoredFlight
from planner.leg.results import Attempt
from planner.leg.solver import LegSolution
from planner.trajectory import LegTrajectory

#: Two converged starts whose spline control points lie within this (km) and final times
#: within :data:`SAME_SOLVE_S` of each other are one optimum reached twice (a re-plan's warm
#: start and the bow on its side often are): only the first is repaired.
SAME_SOLVE_KM = 0.05
SAME_SOLVE_S = 0.5


@dataclass(frozen=True)
class Candidate:
    """One start's solve, its trajectory and how it scores on the tables."""

    offset_km: float
    solution: LegSolution
    trajectory: LegTrajectory
    flight: ScoredFlight
    #: How the start was made: ``bowed`` (a lateral bow; 0 is the straight start),
    #: ``zone_free`` (the shortest zone-free flight), ``straightened`` (a chosen track with
    #: its wasted flight outside the zones cut out), ``previous`` (a re-plan's warm start),
    #: ``around`` (a re-plan's flight around the new zones its chosen track entered) or
    #: ``joined`` (a re-planned leg again from its own solution, its join made exact).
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


def choose_within_limits(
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
        if any(same_solve(candidate, other) for other in tried):
            continue  # its repair would be the other's, solved again (seen: 0.75 s of 2 s)
        tried.append(candidate)
        fixed = repair(candidate)
        repaired[id(candidate)] = fixed
        if best is None or fixed.preference > best.preference:
            best = fixed
    assert best is not None  # converged is not empty
    return best, repaired


def same_solve(a: Candidate, b: Candidate) -> bool:
    """Whether two starts converged to the same solve (control points within SAME_SOLVE_KM)."""
    sa, sb = a.solution, b.solution
    return (
        sa.coefficients_north.shape == sb.coefficients_north.shape
        and abs(sa.final_time_s - sb.final_time_s) <= SAME_SOLVE_S
        and float(np.max(np.abs(sa.coefficients_north - sb.coefficients_north))) <= SAME_SOLVE_KM
        and float(np.max(np.abs(sa.coefficients_east - sb.coefficients_east))) <= SAME_SOLVE_KM
    )
