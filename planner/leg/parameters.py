"""The NLP's parameter vector: what a leg passes to the compiled problem, by name.

One transcription serves every leg of its shape because endpoints, limits, weights and radars
are parameters, not constants. :data:`LEG_PARAMETERS` names the scalars in their order;
:func:`parameter_values` gives their values for a leg, and :class:`ParameterLayout` places both
(and the radars' blocks) in one vector, symbolic or numeric. The added limit points (placed per
solve where the flown samples broke a limit, :mod:`planner.leg.refinement`) are parameters too:
the basis functions' values and derivatives at each point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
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
    """Where each parameter sits: the scalars, the radars, then the added limit points.

    Attributes
    ----------
    n_radars
        Radars modelled.
    added_limit_points, n_coefficients
        Slots for limit points added per solve, and the basis size: each slot holds the
        basis functions' values and first and second derivatives there (3 x p numbers).
    """

    n_radars: int
    added_limit_points: int = 0
    n_coefficients: int = 0

    @property
    def _added_start(self) -> int:
        return len(LEG_PARAMETERS) + len(RADAR_FIELDS) * self.n_radars

    @property
    def size(self) -> int:
        """Length of the parameter vector."""
        return self._added_start + 3 * self.added_limit_points * self.n_coefficients

    def scalar(self, vector: Any, name: str) -> Any:
        """Return the entry ``name`` of a (symbolic) parameter vector."""
        return vector[LEG_PARAMETERS.index(name)]

    def radar(self, vector: Any, k: int) -> Any:
        """Return the block of radar ``k`` (fields in :data:`RADAR_FIELDS` order)."""
        start = len(LEG_PARAMETERS) + len(RADAR_FIELDS) * k
        return vector[start : start + len(RADAR_FIELDS)]

    def added_basis(self, vector: Any, derivative: int) -> Any:
        """Return the basis rows (``added_limit_points`` x p) of one derivative at the points."""
        size = self.added_limit_points * self.n_coefficients
        start = self._added_start + derivative * size
        # Row-major in the vector; CasADi reshapes column-major, hence the transpose.
        return ca.reshape(vector[start : start + size], self.n_coefficients, -1).T

    def pack(self, problem: LegProblem, added_basis: FloatArray | None = None) -> FloatArray:
        """Return the numeric parameter vector of a leg.

        ``added_basis`` is ``(3, added_limit_points, p)``: the basis rows at the added limit
        points (:meth:`planner.leg.nlp.LegNlp.added_basis`).
        """
        if len(problem.radars) != self.n_radars:
            raise ValueError(
                f"radars: got {len(problem.radars)}, expected {self.n_radars} for this "
                "transcription"
            )
        expected = (3, self.added_limit_points, self.n_coefficients)
        rows = np.zeros(expected) if added_basis is None else np.asarray(added_basis, float)
        if rows.shape != expected:
            raise ValueError(f"added_basis: got shape {rows.shape}, expected {expected}")
        values = parameter_values(problem)
        radars = [value for radar in problem.radars for value in _radar_values(radar)]
        return np.concatenate(
            [np.array([values[name] for name in LEG_PARAMETERS] + radars, dtype=float),
             rows.ravel()]
        )  # fmt: skip


def _radar_values(radar: Radar) -> list[float]:
    return [float(getattr(radar, name)) for name in RADAR_FIELDS]
