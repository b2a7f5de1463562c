"""What planning a leg produces: each attempt, and the chosen result with its status."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

from pydantic import ConfigDict
from pydantic.dataclasses import dataclass as pydantic_dataclass

from planner.detour import DetourReport
from planner.evaluation import FlightMetrics
from planner.track import TrackSamples
from planner.trajectory import LegTrajectory

if TYPE_CHECKING:  # a plan document is read without CasADi
    from planner.leg.solver import LegSolution

LegStatus = Literal["succeeded", "straight_line", "failed"]


@pydantic_dataclass(frozen=True, config=ConfigDict(extra="forbid"))
class Attempt:
    """One IPOPT solve of a leg from one initial guess (validated when a plan file is read)."""

    lateral_offset_km: float
    ipopt_status: str
    iterations: int
    solve_time_s: float
    reference_cost: float | None
    #: Rounds of limit points added where the flown samples broke a limit (0: none needed).
    limit_rounds: int = 0
    #: ``bowed`` (a lateral bow, 0: straight), ``zone_free`` (the shortest zone-free flight),
    #: ``straightened`` (a chosen track whose wasted flight outside the zones was cut out,
    #: :data:`planner.leg.start_paths.WASTE_LIMIT`), ``previous`` (a re-plan's warm start: what
    #: was left of the leg, fitted by the spline), ``previous_solve`` (a re-plan's warm start
    #: from the leg's own primal-dual point in the plan in force, where its NLP is unchanged),
    #: ``around`` (a re-plan's shortest flight around the new zones its chosen track entered)
    #: or ``joined`` (a re-planned leg solved again from its own solution, its join to the
    #: kept leg after it made exact).
    start: str = "bowed"

    def line(self) -> str:
        """One line: the start, IPOPT's status and iterations, the cost on the tables."""
        offset = f" {self.lateral_offset_km:+.0f} km" if self.start == "bowed" else ""
        cost = "-" if self.reference_cost is None else f"{self.reference_cost:.0f}"
        return f"{self.start}{offset}: {self.ipopt_status}, {self.iterations} it, cost {cost}"


@dataclass
class LegResult:
    """The chosen solution of one leg, with every attempt that was made.

    ``status`` is ``succeeded`` when IPOPT converged and the result scores no worse on the
    reference evaluator than flying the leg straight from its initial heading (a minimum-radius
    turn toward the end, then the straight line: :func:`planner.track.turn_then_straight`; just
    the straight line when the heading is free); ``straight_line`` when IPOPT converged but that
    straight flight scores better, so the leg flies it (its samples are the straight flight's,
    and ``attempts`` keep what the optimiser found; never with temporal events, whose signature
    limits the straight flight ignores); and ``failed`` when no start converged (then the
    samples are those of the best failed attempt, and must not be flown).

    ``ipopt_status``, ``iterations`` and ``cost`` (the NLP's objective, s) are the chosen
    solve's; ``final_time_s`` and ``reference_cost`` are the flown samples'. ``trajectory`` is
    what is flown as a function of time: the solved spline, or a spline through the straight
    flight's samples.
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
    trajectory: LegTrajectory
    attempts: list[Attempt] = field(default_factory=list)
    #: Indices of the radars the leg's NLP modelled (all are scored).
    modelled_radars: list[int] = field(default_factory=list)
    solution: LegSolution | None = field(default=None, repr=False)
    #: The flown track's zone-free pieces against the shortest zone-free paths.
    detour: DetourReport | None = None

    @property
    def event_times_s(self) -> list[float]:
        """Mission times where the temporal periods begin (empty without events, or if straight)."""
        if self.solution is None or self.status == "straight_line":
            return []
        return list((self.samples.t_s[0] + self.solution.event_times_s).tolist())
