"""The flown track: positions placed in the plan's frame in batches, each on its own line's clock.

The reference is the geodesic inverse of each position alone (geographiclib, an algorithm apart
from the Vincenty inverse the batch uses) and the plan time worked out by hand on each line.
"""

from __future__ import annotations

import math

import pytest
from geographiclib.geodesic import Geodesic

from planner.scenario import Origin
from service.live.flown_track import FlownTrack, HeardPosition
from service.mavlink.conversion import Waypoint

ORIGIN = Origin(lat_deg=35.0, lon_deg=-117.0)


def _line(east_km: float, start_s: float = 0.0) -> list[Waypoint]:
    """Two waypoints 100 km apart due north at ``east_km``, planned 400 s apart from ``start_s``."""
    return [
        Waypoint(0.0, east_km, start_s, None, 100.0),
        Waypoint(100.0, east_km, start_s + 400.0, 250.0, 100.0),
    ]


def _heard(north_km: float, east_km: float, line: list[Waypoint], wall_s: float) -> HeardPosition:
    """A position at (north, east) km of the origin, as GLOBAL_POSITION_INT would bring it."""
    azimuth = math.degrees(math.atan2(east_km, north_km))
    point = Geodesic.WGS84.Direct(
        ORIGIN.lat_deg, ORIGIN.lon_deg, azimuth, math.hypot(north_km, east_km) * 1000.0
    )
    return HeardPosition(wall_s, point["lat2"], point["lon2"], 0.25, 0.0, 1, wall_s, line, [0, 1])


def test_positions_heard_are_placed_together_each_on_the_line_in_force_then() -> None:
    track = FlownTrack(ORIGIN)
    first, second = _line(0.0), _line(20.0, start_s=1000.0)
    # 25 km up the first line (plan time 100 s); then a new mission, the line 20 km east and
    # planned from 1000 s: 50 km up it (1200 s), and 75 km up the first line's ground but heard
    # on the second (1300 s along it, 20 km off it; the first line would say 300 s).
    track.heard(_heard(25.0, 0.0, first, 1.0))
    track.heard(_heard(50.0, 20.0, second, 2.0))
    flown = track.flown  # the two placed together
    assert len(flown) == 2
    track.heard(_heard(75.0, 0.0, second, 3.0))
    assert track.flown is flown and len(flown) == 3  # placed once, added to the same list
    assert [p.wall_s for p in flown] == [1.0, 2.0, 3.0]
    assert [p.plan_time_s for p in flown] == pytest.approx([100.0, 1200.0, 1300.0], abs=1e-3)
    expected = [(25.0, 0.0), (50.0, 20.0), (75.0, 0.0)]
    for point, (north, east) in zip(flown, expected, strict=True):
        # 1 mm: the two geodesic inverses agree far closer than that at 80 km.
        assert math.dist((point.north_km, point.east_km), (north, east)) < 1e-6
    assert track.plan_time_now_s == pytest.approx(1300.0, abs=1e-3)


def test_a_restored_track_keeps_what_is_heard_after_it() -> None:
    track = FlownTrack(ORIGIN)
    track.heard(_heard(10.0, 0.0, _line(0.0), 5.0))
    restored = FlownTrack(ORIGIN)
    restored.heard(_heard(5.0, 0.0, _line(0.0), 4.0))
    track.flown = restored.flown  # as a restart puts the stored positions back
    assert [p.wall_s for p in track.flown] == [4.0, 5.0]


def test_the_pace_is_read_over_the_last_ten_wall_seconds() -> None:
    track = FlownTrack(ORIGIN)
    line = _line(0.0)
    # 20 wall seconds at 1 km per wall second (4 plan seconds on a 400 s / 100 km line), then
    # 10 at 2 km per wall second: the pace is the second's, 8 plan seconds per wall second.
    for wall in range(21):
        track.heard(_heard(1.0 * wall, 0.0, line, float(wall)))
    for k in range(1, 11):
        track.heard(_heard(20.0 + 2.0 * k, 0.0, line, 20.0 + k))
    assert track.pace() == pytest.approx(8.0, rel=1e-6)
    assert FlownTrack(ORIGIN).pace() == 1.0  # nothing heard: unknown
