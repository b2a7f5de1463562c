"""Radar-relative geometry of the aircraft: azimuth, elevation and slant range (Eqs. 13-14).

Coordinates are local (north, east, up) in km. The same code runs on numpy arrays (broadcasting) and
on CasADi SX/MX expressions, so the planner's constraints and the reference evaluator agree exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from planner.symbolic import ops_for


@dataclass(frozen=True)
class RadarGeometry:
    """Aspect of one radar as seen from the aircraft.

    Attributes
    ----------
    azimuth_rad
        Angle from the velocity vector to the line of sight to the radar, positive clockwise
        (toward east from north), in (-pi, pi]: 0 is nose-on, +-pi tail-on.
    elevation_rad
        Elevation of the radar seen from the aircraft; negative for a ground radar below it.
    slant_range_km
        Three-dimensional distance aircraft-radar.
    horizontal_range_km
        Ground distance aircraft-radar (what engagement zones are measured on).
    """

    azimuth_rad: Any
    elevation_rad: Any
    slant_range_km: Any
    horizontal_range_km: Any


def radar_geometry(
    north_km: Any,
    east_km: Any,
    up_km: Any,
    velocity_north: Any,
    velocity_east: Any,
    radar_north_km: Any,
    radar_east_km: Any,
    radar_up_km: Any = 0.0,
) -> RadarGeometry:
    """Compute azimuth, elevation and ranges of a radar from the aircraft state (Eq. 14).

    Parameters
    ----------
    north_km, east_km, up_km
        Aircraft position.
    velocity_north, velocity_east
        Aircraft velocity components (any consistent unit, e.g. km/s or the scaled dn/dtau); only
        their direction matters. Pitch and bank are zero (the paper's assumptions).
    radar_north_km, radar_east_km, radar_up_km
        Radar position.

    Returns
    -------
    RadarGeometry
        Arrays (numpy broadcasting) or CasADi expressions, following the inputs.

    Notes
    -----
    Every arctan is the four-quadrant ``atan2``. With ``d = radar - aircraft`` and heading
    ``xi = atan2(ve, vn)``, Eq. 13 rotates ``d`` into body axes: ``x = d_n cos xi + d_e sin xi``,
    ``y = -d_n sin xi + d_e cos xi``; ``alpha = atan2(y, x)``. Multiplying both by the speed gives
    Eq. 14's form, which needs no heading angle.
    """
    ops = ops_for(north_km, east_km, up_km, velocity_north, velocity_east)
    d_north = radar_north_km - north_km
    d_east = radar_east_km - east_km
    d_up = radar_up_km - up_km
    along = d_north * velocity_north + d_east * velocity_east
    across = -d_north * velocity_east + d_east * velocity_north
    horizontal_sq = d_north**2 + d_east**2
    horizontal = ops.sqrt(horizontal_sq)
    return RadarGeometry(
        azimuth_rad=ops.atan2(across, along),
        elevation_rad=ops.atan2(d_up, horizontal),
        slant_range_km=ops.sqrt(horizontal_sq + d_up**2),
        horizontal_range_km=horizontal,
    )
