"""Bounds of a leg's unknowns and constraint rows: what switches per solve without a rebuild."""

from __future__ import annotations

import math

import numpy as np

from planner.arrays import FloatArray
from planner.leg.nlp import LegNlp, Row
from planner.leg.problem import LegProblem

Bounds = tuple[FloatArray, FloatArray, FloatArray, FloatArray]


def variable_bounds(nlp: LegNlp, problem: LegProblem) -> tuple[FloatArray, FloatArray]:
    """Return ``lbx, ubx``: start clamped, T no faster than top speed, periods' lengths."""
    boundary, vehicle, solver = problem.boundary, problem.vehicle, problem.solver
    layout = nlp.variables
    lbx, ubx = np.full(layout.size, -np.inf), np.full(layout.size, np.inf)
    for first in (layout.north.start, layout.east.start):  # n(0), e(0): clamped coefficients
        lbx[first] = ubx[first] = 0.0
    reach = max(boundary.length_km - solver.final_radius_km, 1e-3) / boundary.length_km
    lbx[layout.theta] = reach  # theta = T / (L / v_max): no faster than top speed
    ubx[layout.theta] = 50.0 * vehicle.speed_max_km_s / vehicle.speed_min_km_s
    for i, at in enumerate(range(layout.events.start, layout.events.stop)):
        lbx[at] = 0.0
        # Low-PND periods (odd) are short (T_{2i+1} << T_{2i}); high-PND ones may fill the leg.
        ubx[at] = problem.temporal.low_pnd_max_fraction if i % 2 else 1.0
    return lbx, ubx


def row_bounds(problem: LegProblem) -> dict[Row, tuple[float, float]]:
    """Lower and upper bound of every row of each constraint block, for ``problem``."""
    boundary, vehicle, solver = problem.boundary, problem.vehicle, problem.solver
    ratio_sq = (vehicle.speed_min_km_s / vehicle.speed_max_km_s) ** 2
    heading_imposed = boundary.imposed_heading_rad is not None
    v0 = boundary.initial_velocity_km_s
    # The previous leg's end speed may sit a hair outside the bounds (they hold at the
    # constraint points, not between them); an equality outside the bound at the same point
    # would make the leg infeasible, so the imposed speed is clipped into them.
    v0_ratio_sq = (
        min(max(math.hypot(*v0) / vehicle.speed_max_km_s, math.sqrt(ratio_sq)), 1.0) ** 2
        if v0 is not None
        else 0.0
    )
    free = (-np.inf, np.inf)
    return {
        Row.SPEED: (ratio_sq, 1.0),
        Row.CURVATURE: (-1.0, 1.0),
        Row.ADDED_SPEED: (ratio_sq, 1.0),
        Row.ADDED_CURVATURE: (-1.0, 1.0),
        Row.CORRIDOR: (-1.0, 1.0),
        Row.FINAL_POSITION: (-np.inf, 1.0),
        Row.FINAL_HEADING: (math.cos(math.radians(solver.final_heading_tolerance_deg)), np.inf),
        Row.INITIAL_HEADING_CROSS: (0.0, 0.0) if heading_imposed else free,
        Row.INITIAL_HEADING_ALONG: (0.0, np.inf) if heading_imposed else free,
        Row.INITIAL_SPEED: (v0_ratio_sq, v0_ratio_sq) if v0 is not None else free,
        Row.EVENT_DURATIONS: (1.0, 1.0),
        Row.SIGNATURE_LIMIT: (-np.inf, 0.0),
        Row.LIFT: (0.0, 0.0),
    }


def leg_bounds(nlp: LegNlp, problem: LegProblem) -> Bounds:
    """Return ``lbx, ubx, lbg, ubg`` of a leg."""
    lbx, ubx = variable_bounds(nlp, problem)
    table = row_bounds(problem)
    lower = [np.full(size, table[row][0]) for row, size in nlp.rows]
    upper = [np.full(size, table[row][1]) for row, size in nlp.rows]
    used = len(problem.added_limit_tau)
    for (row, _), low, up in zip(nlp.rows, lower, upper, strict=True):
        if row in (Row.ADDED_SPEED, Row.ADDED_CURVATURE):
            low[used:], up[used:] = -np.inf, np.inf  # slots not placed in this solve
    if problem.boundary.imposed_heading_rad is not None:
        # The first point's position and heading are the previous leg's end, not unknowns:
        # a limit there is met or not whatever the leg does (a leg starting at a target
        # after a low-PND period would be infeasible at its first point), so it is dropped.
        for (row, _), up in zip(nlp.rows, upper, strict=True):
            if row is Row.SIGNATURE_LIMIT:
                up[0] = np.inf
    return lbx, ubx, np.concatenate(lower), np.concatenate(upper)
