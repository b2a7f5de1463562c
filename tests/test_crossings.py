"""Zone-edge crossings against flights worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from planner.crossings import zone_crossings
from planner.scenario import Radar
from planner.track import TrackSamples


def _straight(
    start_km: tuple[float, float], velocity_km_s: tuple[float, float], t_s: float
) -> TrackSamples:
    t = np.arange(0.0, t_s + 1e-9, 1.0)
    vn, ve = velocity_km_s
    return TrackSamples(
        t, start_km[0] + vn * t, start_km[1] + ve * t, np.full(t.size, vn), np.full(t.size, ve)
    )


def test_a_pass_over_the_radar_enters_nose_in_and_leaves_tail_out() -> None:
    # North at 0.25 km/s from 60 km south of a 40 km zone: the edge at t = 80 s and 400 s.
    samples = _straight((-60.0, 0.0), (0.25, 0.0), 600.0)
    entry, exit_ = zone_crossings(samples, [Radar(name="R1", north_km=0.0, east_km=0.0)], 12.0)
    assert (entry.kind, entry.aspect, exit_.kind, exit_.aspect) == (
        "entry",
        "nose-in",
        "exit",
        "tail-out",
    )
    assert entry.t_s == pytest.approx(80.0, abs=1e-9) and exit_.t_s == pytest.approx(
        400.0, abs=1e-9
    )
    assert entry.north_km == pytest.approx(-40.0, abs=1e-9) and exit_.north_km == pytest.approx(
        40.0
    )
    assert entry.aspect_deg == pytest.approx(0.0, abs=1e-9)
    assert exit_.aspect_deg == pytest.approx(180.0, abs=1e-9)


def test_a_chord_off_the_centre_is_a_beam_crossing_at_its_own_aspect() -> None:
    # East along north = 32 km through a 40 km zone: the edge at east = -24 and +24 km, where the
    # radar is 53.13 degrees right of the nose (atan2(32, 24)) on the way in, 126.87 on the way out.
    samples = _straight((32.0, -60.0), (0.0, 0.25), 480.0)
    entry, exit_ = zone_crossings(samples, [Radar(name="R1", north_km=0.0, east_km=0.0)], 12.0)
    assert entry.east_km == pytest.approx(-24.0, abs=1e-6) and exit_.east_km == pytest.approx(
        24.0, abs=1e-6
    )
    # The aspect is the nearer sample's (within 0.25 km of the edge): 0.4 degrees of tolerance.
    assert entry.aspect_deg == pytest.approx(53.13, abs=0.4) and entry.aspect == "beam"
    assert exit_.aspect_deg == pytest.approx(126.87, abs=0.4) and exit_.aspect == "beam"


def test_a_flight_that_never_reaches_a_zone_crosses_nothing() -> None:
    samples = _straight((-60.0, 50.0), (0.25, 0.0), 480.0)
    assert zone_crossings(samples, [Radar(name="R1", north_km=0.0, east_km=0.0)], 12.0) == []
