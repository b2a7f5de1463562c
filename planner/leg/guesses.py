"""Initial points of a leg NLP: bowed lines, fits of any sampled path, added events, rescaling."""

from __future__ import annotations

import math

import numpy as np

from planner.arrays import FloatArray
from planner.leg.nlp import LegNlp
from planner.leg.problem import LegBoundary
from planner.leg.solver import LegSolution


def initial_point(
    nlp: LegNlp,
    boundary: LegBoundary,
    north_km: FloatArray,
    east_km: FloatArray,
    tau: FloatArray,
    theta: float,
) -> FloatArray:
    """Return the unknowns of the spline closest to a path sampled at ``tau``.

    ``theta`` is T in units of L / v_max; event durations start equal; lifted copies are set
    consistent with the coefficients.
    """
    (n0, e0), length = boundary.start_km, boundary.length_km
    basis, layout = nlp.basis, nlp.variables
    xi_n = basis.fit(tau, (np.asarray(north_km) - n0) / length)
    xi_e = basis.fit(tau, (np.asarray(east_km) - e0) / length)
    xi_n[0] = xi_e[0] = 0.0
    events = np.full(layout.temporal_events, 1.0 / max(layout.temporal_events, 1))
    lifted = np.zeros((0, nlp.tau.size))
    if layout.n_lifted:
        b0, b1 = basis.matrix(nlp.tau), basis.matrix(nlp.tau, 1)
        lifted = np.vstack([b0 @ xi_n, b0 @ xi_e, b1 @ xi_n, b1 @ xi_e])
    return np.concatenate([xi_n, xi_e, [theta], events, lifted.ravel(order="F")])


def bowed_guess(nlp: LegNlp, boundary: LegBoundary, lateral_offset_km: float = 0.0) -> FloatArray:
    """Return the straight leg at top speed, bowed sideways by ``lateral_offset_km``.

    The bow is a half sine, positive to the right of the direction of travel.
    """
    (n0, e0), (nf, ef) = boundary.start_km, boundary.end_km
    un, ue = boundary.direction
    along = np.linspace(0.0, 1.0, 8 * nlp.basis.n_coefficients)
    bow = lateral_offset_km * np.sin(np.pi * along)
    north = n0 + along * (nf - n0) - bow * ue
    east = e0 + along * (ef - e0) + bow * un
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(north), np.diff(east)))])
    # Flown at constant speed (tau proportional to arc length): parametrised by ``along``, a
    # bowed path would be fastest at its ends, 19 % over v_max for fig7's bow, and IPOPT's first
    # steps would throw the path into the zones to repair that (measured on the fixed-time
    # flatsys comparison: 114 iterations from the uneven guess).
    return initial_point(
        nlp, boundary, north, east, tau=arc / arc[-1], theta=arc[-1] / boundary.length_km
    )


def with_events(
    nlp: LegNlp, x_without_events: FloatArray, durations: FloatArray | None = None
) -> FloatArray:
    """Unknowns of ``nlp`` (a shape with events) from those of the same shape without them.

    The periods start with ``durations`` (fractions of the leg; default equal); coefficients, T
    and lifted copies are kept.
    """
    core = nlp.variables.events.start
    n = nlp.variables.temporal_events
    events = np.full(n, 1.0 / max(n, 1)) if durations is None else np.asarray(durations)
    return np.concatenate([x_without_events[:core], events, x_without_events[core:]])


def rescaled(nlp: LegNlp, solution: LegSolution, boundary: LegBoundary) -> FloatArray:
    """Return ``solution``'s unknowns for ``boundary``: the same flight, scaled by its ends.

    The unknowns hold positions relative to the leg's start in units of its length, and T in
    units of length / v_max; a leg whose ends moved (a re-plan's exact join, the previous leg
    ending elsewhere in its end circle) gets the solved flight itself as its start, not the
    flight stretched onto the new ends.
    """
    (n0, e0), length = solution.start_km, math.dist(solution.start_km, solution.end_km)
    (n1, e1), new_length = boundary.start_km, boundary.length_km
    scale = length / new_length
    offset = ((n0 - n1) / new_length, (e0 - e1) / new_length)
    layout = nlp.variables
    x = np.array(solution.x, dtype=float)
    x[layout.north] = scale * x[layout.north] + offset[0]
    x[layout.east] = scale * x[layout.east] + offset[1]
    x[layout.theta] *= scale
    if layout.n_lifted:  # (north, east, d north / d tau, d east / d tau) at each cost point
        lifted = x[layout.lifted].reshape(4, -1, order="F")
        lifted[:2] = scale * lifted[:2] + np.array(offset)[:, None]
        lifted[2:] *= scale
        x[layout.lifted] = lifted.ravel(order="F")
    return x
