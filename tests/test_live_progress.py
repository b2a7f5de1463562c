"""A vehicle's plan time read off the waypoint line, and the line's point at a plan time.

Hand-worked on a two-segment line: 10 km east in 40 s, then 10 km north in 60 s.
"""

from __future__ import annotations

import pytest

from service.live.progress import line_position_km, plan_time_s
from service.mavlink.conversion import Waypoint

LINE = [
    Waypoint(0.0, 0.0, 0.0, None, 50.0),
    Waypoint(0.0, 10.0, 40.0, 250.0, 50.0),
    Waypoint(10.0, 10.0, 100.0, 166.7, 50.0),
]
SEQS = [1, 2, 3]


def test_plan_time_is_read_off_the_segment_flown() -> None:
    # A quarter along the first segment, 0.3 km beside it: 10 s.
    assert plan_time_s(LINE, SEQS, 2, 0.3, 2.5) == pytest.approx(10.0, abs=1e-12)
    # Half way up the second: 40 + 30 s.
    assert plan_time_s(LINE, SEQS, 3, 5.0, 10.0) == pytest.approx(70.0, abs=1e-12)
    # Beyond the segment's end it is the end's time, not later.
    assert plan_time_s(LINE, SEQS, 2, 0.0, 12.0) == pytest.approx(40.0, abs=1e-12)


def test_the_line_position_is_the_inverse_of_the_plan_time() -> None:
    assert line_position_km(LINE, 10.0) == pytest.approx((0.0, 2.5), abs=1e-12)
    assert line_position_km(LINE, 70.0) == pytest.approx((5.0, 10.0), abs=1e-12)
    assert line_position_km(LINE, 40.0) == pytest.approx((0.0, 10.0), abs=1e-12)
    for t_s in (0.0, 3.7, 39.9, 40.1, 99.0):
        north, east = line_position_km(LINE, t_s)
        current = 2 if t_s < 40.0 else 3
        assert plan_time_s(LINE, SEQS, current, north, east) == pytest.approx(t_s, abs=1e-9)
    # Clamped to the line's ends.
    assert line_position_km(LINE, -5.0) == (0.0, 0.0)
    assert line_position_km(LINE, 500.0) == (10.0, 10.0)
