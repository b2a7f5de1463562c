"""One leg as data: its shape (what fixes the NLP's structure), its boundary and its problem."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from planner.scenario import Objective, Radar, SolverOptions, Temporal, Vehicle


@dataclass(frozen=True)
class LegShape:
    """Everything that fixes the NLP's structure; legs with equal shapes share one solver."""

    n_radars: int
    intervals: int
    order: int
    smoothness: int
    collocation_points: int
    constraint_points: int
    guidance: str
    objective: str
    temporal_events: int = 0
    #: Slots for limit points the solver adds where the flown samples broke a limit.
    added_limit_points: int = 0

    @property
    def identifier(self) -> str:
        """A C identifier naming this shape (for compiled libraries)."""
        fields = (
            f"r{self.n_radars}", f"l{self.intervals}", f"k{self.order}", f"m{self.smoothness}",
            f"c{self.collocation_points}", f"q{self.constraint_points}", self.guidance,
            self.objective, f"ev{self.temporal_events}", f"a{self.added_limit_points}",
        )  # fmt: skip
        return "leg_" + "_".join(re.sub(r"\W", "_", f) for f in fields)

    @classmethod
    def of(
        cls,
        n_radars: int,
        solver: SolverOptions,
        guidance: str,
        objective: Objective,
        temporal: Temporal | None = None,
    ) -> LegShape:
        """Shape of a leg with these settings."""
        return cls(
            n_radars,
            solver.intervals,
            solver.order,
            solver.smoothness,
            solver.collocation_points,
            solver.constraint_points,
            guidance,
            objective.kind,
            temporal.events_per_leg if temporal is not None and temporal.enabled else 0,
        )


@dataclass(frozen=True)
class LegBoundary:
    """Where a leg starts and ends.

    Attributes
    ----------
    start_km, end_km
        (north, east) of the leg's endpoints.
    next_direction
        Unit (north, east) direction the aircraft should head at the end (toward the next
        waypoint, or along the leg on the last one).
    initial_velocity_km_s
        (north, east) velocity to start with (receding horizon), or None.
    initial_heading_rad
        Heading to start with when no velocity is imposed, or None (free).
    """

    start_km: tuple[float, float]
    end_km: tuple[float, float]
    next_direction: tuple[float, float]
    initial_velocity_km_s: tuple[float, float] | None = None
    initial_heading_rad: float | None = None

    @property
    def length_km(self) -> float:
        """Straight-line length of the leg."""
        return math.dist(self.start_km, self.end_km)

    @property
    def imposed_heading_rad(self) -> float | None:
        """Heading the leg must start with (from its initial velocity or heading), or None."""
        if self.initial_velocity_km_s is not None:
            return math.atan2(self.initial_velocity_km_s[1], self.initial_velocity_km_s[0])
        return self.initial_heading_rad

    @property
    def direction(self) -> tuple[float, float]:
        """Unit (north, east) vector from the start to the end."""
        (n0, e0), (nf, ef) = self.start_km, self.end_km
        return (nf - n0) / self.length_km, (ef - e0) / self.length_km


@dataclass(frozen=True)
class LegProblem:
    """One leg as data: where it runs, who flies, who watches, what it minimises, how to solve."""

    boundary: LegBoundary
    vehicle: Vehicle
    radars: list[Radar]
    objective: Objective
    solver: SolverOptions
    temporal: Temporal = field(default_factory=Temporal)
    #: Where (tau in [0, 1]) limit points were added for this solve; at most the shape's
    #: ``added_limit_points``.
    added_limit_tau: tuple[float, ...] = ()
