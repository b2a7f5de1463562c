"""The scenario's local north/east frame and WGS84, through pymap3d (no flat-earth formulas).

The planner works in km north/east of the scenario origin, on the paper's flat model. The frame
is the azimuthal equidistant projection about the origin: a point (n, e) lies at geodesic distance
hypot(n, e) from the origin, at bearing atan2(e, n), on the WGS84 ellipsoid. pymap3d's Vincenty
direct and inverse solutions do the work (accurate to well under a millimetre), so a point 500 km
away comes back to itself within micrometres, and heights stay separate from horizontal position.

Why not a tangent plane (``pymap3d.ned2geodetic`` with down = 0): a tangent plane rises above the
ellipsoid away from its origin (4.5 km at 240 km), so the latitude/longitude of a plane point is
that of a ground point shifted by h sin(d / R), about 170 m at fig9's far end, and two planes about
different origins (a vehicle's and a scenario's) disagree by that much. Measured here: a mock
flight scored in a tangent-plane frame seemed 790 m off its plan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pymap3d.vincenty import vdist, vreckon

from planner.arrays import FloatArray
from planner.scenario import Origin


@dataclass(frozen=True)
class GeodeticPoints:
    """Geodetic coordinates (WGS84) of one or more points."""

    lat_deg: FloatArray
    lon_deg: FloatArray
    alt_m: FloatArray


def _wrap_lon(lon_deg: FloatArray) -> FloatArray:
    out: FloatArray = (np.asarray(lon_deg, dtype=float) + 180.0) % 360.0 - 180.0
    return out


def local_to_geodetic(
    origin: Origin, north_km: ArrayLike, east_km: ArrayLike, up_km: ArrayLike = 0.0
) -> GeodeticPoints:
    """Convert local north/east (km, azimuthal equidistant about ``origin``) and up to WGS84.

    Parameters
    ----------
    origin
        Geodetic origin of the local frame (its ``alt_m`` is the height of up = 0).
    north_km, east_km, up_km
        Local coordinates; arrays broadcast.

    Returns
    -------
    GeodeticPoints
        Latitude, longitude (deg, longitude in [-180, 180)) and height (m) above the ellipsoid.
    """
    n, e, u = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (north_km, east_km, up_km)))
    distance_m = np.hypot(n, e) * 1000.0
    bearing_deg = np.degrees(np.arctan2(e, n)) % 360.0
    lat, lon = vreckon(origin.lat_deg, origin.lon_deg, distance_m.ravel(), bearing_deg.ravel())
    lat = np.where(distance_m.ravel() > 0, np.asarray(lat, dtype=float), origin.lat_deg)
    lon = np.where(distance_m.ravel() > 0, np.asarray(lon, dtype=float), origin.lon_deg)
    return GeodeticPoints(
        np.asarray(lat, dtype=float).reshape(n.shape),
        _wrap_lon(np.asarray(lon, dtype=float)).reshape(n.shape),
        origin.ellipsoid_height_m + 1000.0 * u,
    )


def geodetic_to_local(
    origin: Origin, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike = 0.0
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Convert WGS84 to local north/east/up in km (the inverse of :func:`local_to_geodetic`)."""
    lat, lon, alt = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (lat_deg, lon_deg, alt_m))
    )
    flat_lat, flat_lon = lat.ravel(), lon.ravel()
    distance_m, bearing_deg = np.zeros(flat_lat.size), np.zeros(flat_lat.size)
    # pymap3d 3.2's vectorised vdist divides by sin(sigma) = 0 for a point on the origin, and its
    # fallback then sets sin(alpha) = 0 for every point of the batch: 0.45 % off in east at 35 N
    # for all the others (seen importing a route that starts at home). Those points are 0 km.
    away = (flat_lat != origin.lat_deg) | (flat_lon != origin.lon_deg)
    if away.any():
        d_m, b_deg = vdist(origin.lat_deg, origin.lon_deg, flat_lat[away], flat_lon[away])
        distance_m[away], bearing_deg[away] = d_m, b_deg
    distance_km = distance_m.reshape(lat.shape) / 1000.0
    bearing = np.radians(bearing_deg.reshape(lat.shape))
    return (
        distance_km * np.cos(bearing),
        distance_km * np.sin(bearing),
        (alt - origin.ellipsoid_height_m) / 1000.0,
    )
