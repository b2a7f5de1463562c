"""The detection part of a leg's running cost: per cost point and radar, a small CasADi function.

The function is mapped over the cost points, so IPOPT's Hessian is assembled from small
per-point blocks rather than one big symbolic graph. It returns, per point, the hazard
-ln(1 - PD) / scan period (the cumulative-risk integrand), 1 - PD (for PND, Eq. 16), a
zone indicator that is exactly 0 outside the zone (for the signature limit of Sec. III.C) and
log10 s.
"""

from __future__ import annotations

from typing import Any

import casadi as ca

from planner.detection import PD_CAP
from planner.geometry import radar_geometry
from planner.guidance.base import GuidanceModel
from planner.leg.parameters import RADAR_FIELDS

#: Width (km) of the smooth step that stands in for the engagement zone's edge in the optimiser.
ZONE_EDGE_WIDTH_KM = 0.5


def detection_at_point(model: GuidanceModel) -> ca.Function:
    """Return ``f(n, e, dn, de, alt, radar) -> (hazard, 1 - PD, in_zone, log10 s)`` for one point.

    ``radar`` is the block of :data:`planner.leg.parameters.RADAR_FIELDS`; velocities may be in
    any unit (only their direction matters).
    """
    sym = ca.MX.sym if model.needs_mx else ca.SX.sym
    pn: Any = sym("n")
    pe: Any = sym("e")
    pdn: Any = sym("dn")
    pde: Any = sym("de")
    alt: Any = sym("alt")
    radar: Any = sym("radar", len(RADAR_FIELDS))
    rn, re, ru, radius, scan = (radar[i] for i in range(len(RADAR_FIELDS)))
    geo = radar_geometry(pn, pe, alt, pdn, pde, rn, re, ru)
    horizontal = ca.sqrt((rn - pn) ** 2 + (re - pe) ** 2 + 1e-6)
    signature = model.signature_function(geo.elevation_rad, geo.azimuth_rad)
    pd = model.pd_function(signature, geo.slant_range_km)
    inside = 0.5 * (1 + ca.tanh((radius - horizontal) / ZONE_EDGE_WIDTH_KM))
    pd_zone = ca.fmin(ca.fmax(pd, 0.0), 1.0) * inside
    step = ca.fmin(ca.fmax((radius - horizontal) / ZONE_EDGE_WIDTH_KM, 0.0), 1.0)
    return ca.Function(
        "detection_at_point",
        [pn, pe, pdn, pde, alt, radar],
        [
            # The cap: a smooth stand-in for the evaluator's min(PD, 0.99).
            -ca.log(1 - PD_CAP * pd_zone) / scan,
            # 1 - PD itself, not its log: at PD = 1 (a raw network's PD clamps there)
            # log(0) = -inf, and reverse mode through the mapped function multiplies that
            # output's zero seed by it: NaN gradients even where only the hazard is used (seen
            # with the compiled 'ann' model).
            1 - pd_zone,
            # For the signature limit the zone indicator must be exactly 0 outside the zone (a
            # tanh tail times a beam signature would make any nearby flight infeasible): a C1
            # smoothstep from the edge to 0.5 km inside.
            step**2 * (3 - 2 * step),
            ca.log10(ca.fmax(signature, 1e-6)),
        ],
    )
