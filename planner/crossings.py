"""Where a flight crosses an engagement zone's edge, and how it faces the radar there.

The paper's low-observable flights enter a zone nose-in (the radar dead ahead, where the
signature is smallest) and leave it tail-out; an operator checks that on the map. A crossing is
found between two samples whose horizontal ranges straddle the zone's radius, interpolated
linearly, with the aspect (:func:`planner.evaluation.radar_geometry_along`'s azimuth: 0
nose-on, 180 tail-on) at the sample nearer the edge.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from planner.arrays import FloatArray
from planner.evaluation import radar_geometry_along
from planner.scenario import Radar
from planner.track import TrackSamples

#: An entry within this many degrees of nose-on is marked nose-in.
NOSE_IN_MAX_DEG = 45.0
#: An exit within this many degrees of tail-on is marked tail-out.
TAIL_OUT_MAX_DEG = 45.0

CrossingKind = Literal["entry", "exit"]
CrossingAspect = Literal["nose-in", "tail-out", "beam"]


@dataclass(frozen=True)
class ZoneCrossing:
    """One crossing of a zone's edge.

    Attributes
    ----------
    radar
        The radar's name.
    kind
        ``entry`` into the zone or ``exit`` from it.
    t_s, north_km, east_km
        When and where (interpolated on the edge).
    aspect_deg
        Angle from the velocity to the line of sight to the radar, in [0, 180]: 0 nose-on.
    aspect
        ``nose-in`` (an entry within :data:`NOSE_IN_MAX_DEG` of nose-on), ``tail-out`` (an exit
        within :data:`TAIL_OUT_MAX_DEG` of tail-on) or ``beam`` (anything else).
    """

    radar: str
    kind: CrossingKind
    t_s: float
    north_km: float
    east_km: float
    aspect_deg: float
    aspect: CrossingAspect


def zone_crossings(
    samples: TrackSamples, radars: list[Radar], altitude_km: float
) -> list[ZoneCrossing]:
    """Return every zone-edge crossing of the samples, in time order."""
    found: list[ZoneCrossing] = []
    for k, radar in enumerate(radars):
        geo = radar_geometry_along(samples, radar, altitude_km)
        inside_margin = radar.engagement_radius_km - np.asarray(geo.horizontal_range_km)
        inside = inside_margin >= 0
        for i in (int(j) for j in np.flatnonzero(inside[1:] != inside[:-1])):
            a, b = inside_margin[i], inside_margin[i + 1]
            w = float(a / (a - b))  # where the margin is 0, between sample i and i + 1
            nearer = i if abs(a) <= abs(b) else i + 1
            aspect_deg = float(np.degrees(abs(geo.azimuth_rad[nearer])))
            kind: CrossingKind = "entry" if inside[i + 1] else "exit"
            aspect: CrossingAspect = "beam"
            if kind == "entry" and aspect_deg <= NOSE_IN_MAX_DEG:
                aspect = "nose-in"
            elif kind == "exit" and aspect_deg >= 180.0 - TAIL_OUT_MAX_DEG:
                aspect = "tail-out"
            found.append(
                ZoneCrossing(
                    radar=radar.name or f"R{k + 1}", kind=kind,
                    t_s=_between(samples.t_s, i, w), north_km=_between(samples.north_km, i, w),
                    east_km=_between(samples.east_km, i, w),
                    aspect_deg=aspect_deg, aspect=aspect,
                )
            )  # fmt: skip
    return sorted(found, key=lambda c: c.t_s)


def _between(values: FloatArray, i: int, w: float) -> float:
    """Return the value a fraction ``w`` of the way from sample ``i`` to sample ``i + 1``."""
    return float(values[i] + w * (values[i + 1] - values[i]))
