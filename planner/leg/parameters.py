"""The NLP's parameter vector: what a leg passes to the compiled problem, by name.

One transcription serves every leg of its shape because endpoints, limits, weights and radars
are parameters, not constants. :data:`LEG_PARAMETERS` names the scalars in their order;
:func:`parameter_values` gives their values for a leg, and :class:`ParameterLayout` places both
(and the radars' blocks) in one vector, symbolic or numeric.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.arrays import FloatArray
from planner.leg.problem import LegProblem
from planner.scenario import Radar

#: The scalar parameters of a leg, in the order they sit in the vector.
LEG_PARAMETERS: tuple[str, ...] = (
    "start_n", "start_e", "end_n", "end_e", "next_n", "next_e",
    "heading_n", "heading_e", "initial_speed",
    "speed_min", "speed_max", "turn_radius", "final_radius", "cos_heading_tol", "altitude",
    "time_weight", "risk_weight", "speed_weight", "pnd_weight",
    "corridor", "length_scale", "time_scale", "log_signature_max",
)  # fmt: skip
#: What each radar contributes to the vector, in order.
RADAR_FIELDS: tuple[str, ...] = (
    "north_km", "east_km", "up_km", "engagement_radius_km", "scan_period_s",
)  # fmt: skip


def parameter_values(problem: LegProblem) -> dict[str, float]:
    """Return the value of every name in :data:`LEG_PARAMETERS` for ``problem``."""
    boundary, vehicle, objective, solver = (
        problem.boundary, problem.vehicle, problem.objective, problem.solver,
    )  # fmt: skip
    heading = boundary.imposed_heading_rad
    v0 = boundary.initial_velocity_km_s
    return {
        "start_n": boundary.start_km[0],
        "start_e": boundary.start_km[1],
        "end_n": boundary.end_km[0],
        "end_e": boundary.end_km[1],
        "next_n": boundary.next_direction[0],
        "next_e": boundary.next_direction[1],
        "heading_n": math.cos(heading) if heading is not None else 1.0,
        "heading_e": math.sin(heading) if heading is not None else 0.0,
        "initial_speed": math.hypot(*v0) if v0 is not None else 0.0,
        "speed_min": vehicle.speed_min_km_s,
        "speed_max": vehicle.speed_max_km_s,
        "turn_radius": vehicle.min_turn_radius_km,
        "final_radius": solver.final_radius_km,
        "cos_heading_tol": math.cos(math.radians(solver.final_heading_tolerance_deg)),
        "altitude": vehicle.altitude_km,
        "time_weight": objective.time_weight,
        "risk_weight": objective.risk_weight,
        "speed_weight": objective.speed_weight,
        "pnd_weight": objective.pnd_weight,
        "corridor": solver.corridor_km,
        "length_scale": boundary.length_km,
        "time_scale": boundary.length_km / vehicle.speed_max_km_s,
        "log_signature_max": math.log10(problem.temporal.high_pnd_signature_max),
    }


@dataclass(frozen=True)
class ParameterLayout:
    """Where each parameter sits: the scalars of :data:`LEG_PARAMETERS`, then the radars."""

    n_radars: int

    @property
    def size(self) -> int:
        """Length of the parameter vector."""
        return len(LEG_PARAMETERS) + len(RADAR_FIELDS) * self.n_radars

    def scalar(self, vector: Any, name: str) -> Any:
        """Return the entry ``name`` of a (symbolic) parameter vector."""
        return vector[LEG_PARAMETERS.index(name)]

    def radar(self, vector: Any, k: int) -> Any:
        """Return the block of radar ``k`` (fields in :data:`RADAR_FIELDS` order)."""
        start = len(LEG_PARAMETERS) + len(RADAR_FIELDS) * k
        return vector[start : start + len(RADAR_FIELDS)]

    def pack(self, problem: LegProblem) -> FloatArray:
        """Return the numeric parameter vector of a leg."""
        if len(problem.radars) != self.n_radars:
            raise ValueError(
                f"radars: got {len(problem.radars)}, expected {self.n_radars} for this "
                "transcription"
            )
        values = parameter_values(problem)
        radars = [value for radar in problem.radars for value in _radar_values(radar)]
        return np.array([values[name] for name in LEG_PARAMETERS] + radars, dtype=float)


def _radar_values(radar: Radar) -> list[float]:
    return [float(getattr(radar, name)) for name in RADAR_FIELDS]
