"""The reference evaluator against flights worked out by hand from the printed tables.

Every planner assertion is relative to :func:`planner.evaluation.evaluate_track`, so it gets
its own check against numbers derived here, on paper, from Table 1 and Table 2 and the rule of
FACTS.md ("The reference evaluator"). The radar stands at the aircraft's altitude, so the
elevation is 0 everywhere and the slant range is the horizontal one.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from planner.evaluation import evaluate_track
from planner.scenario import Radar, Vehicle
from planner.track import TrackSamples

ALTITUDE_KM = 12.0
VEHICLE = Vehicle(
    altitude_km=ALTITUDE_KM, speed_min_km_s=0.1, speed_max_km_s=0.3, min_turn_radius_km=1.0
)
SCAN_S = 10.0


def _ranges_at(log10_s: float) -> dict[float, float]:
    """Table 2 columns' ranges at a signature between two rows, linear in log10 s (by hand)."""
    rows = {  # signature exponent: ranges at PD 0.99, 0.50, 0.10, 0.01 (as printed)
        0: (275.0, 348.2, 402.1, 475.2),
        -1: (154.6, 195.8, 226.1, 267.2),
        -4: (27.5, 34.8, 40.2, 47.5),
        -5: (15.5, 19.6, 22.6, 26.7),
    }
    upper = math.ceil(log10_s)
    t = upper - log10_s
    high, low = rows[upper], rows[upper - 1]
    return {
        pd: h + t * (lo - h) for pd, h, lo in zip((0.99, 0.5, 0.1, 0.01), high, low, strict=True)
    }


def _pd(range_km: float, ranges: dict[float, float]) -> float:
    """PD by the rule: 0.99 inside r_0.99, linear between columns, 0 beyond r_0.01."""
    columns = sorted(ranges.items(), key=lambda c: c[1])  # by range
    if range_km <= columns[0][1]:
        return 0.99
    for (pd_a, r_a), (pd_b, r_b) in itertools.pairwise(columns):
        if range_km <= r_b:
            return pd_a + (range_km - r_a) / (r_b - r_a) * (pd_b - pd_a)
    return 0.0


def _u_log_u(u: float) -> float:
    """An antiderivative of ln u."""
    return u * math.log(u) - u


def test_a_circle_abeam_of_a_radar() -> None:
    """Circling a radar 320 km away: azimuth 90 deg (beam), s = 0.5 (Table 1, elevation 0).

    At s = 0.5 the PD 0.50 and 0.10 ranges are 302.32 and 349.12 km, so PD = 0.3489 at 320 km:
    -ln(1 - 0.3489) = 0.4291 detecting scans per 10 s look; 100 s of it: 4.291, P = 0.9863.
    """
    ranges = _ranges_at(math.log10(0.5))
    assert ranges[0.5] == pytest.approx(302.323, abs=1e-3)
    assert ranges[0.1] == pytest.approx(349.119, abs=1e-3)
    pd = _pd(320.0, ranges)
    assert pd == pytest.approx(0.34890, abs=1e-5)
    radius, speed = 320.0, 0.25
    t = np.arange(0.0, 100.0 + 1e-9, 0.5)
    angle = speed * t / radius
    samples = TrackSamples(
        t, radius * np.cos(angle), radius * np.sin(angle),
        -speed * np.sin(angle), speed * np.cos(angle),
    )  # fmt: skip
    radar = Radar(north_km=0.0, east_km=0.0, up_km=ALTITUDE_KM, engagement_radius_km=1000.0)
    metrics = evaluate_track(samples, [radar], VEHICLE)
    expected = 100.0 / SCAN_S * -math.log(1 - pd)
    assert expected == pytest.approx(4.291, abs=1e-3)
    assert metrics.expected_detections == pytest.approx(expected, rel=1e-6)
    assert metrics.detection_probability == pytest.approx(1 - math.exp(-expected), rel=1e-6)
    assert metrics.radars[0].max_pd == pytest.approx(pd, rel=1e-6)
    assert metrics.time_in_zones_s == pytest.approx(100.0)
    assert metrics.pnd_min == pytest.approx(1 - pd, rel=1e-6)


def test_a_straight_pass_nose_on_into_a_zone() -> None:
    """Straight at the radar from its zone's edge (40 km) to 20 km, at 0.25 km/s (80 s).

    Nose-on (azimuth 0), elevation 0: s = 5e-5 (Table 1). Its ranges, between the 1e-4 and 1e-5
    rows: r_0.99 23.888, r_0.50 30.224, r_0.10 34.902, r_0.01 41.239 km. PD rises linearly in
    range between them, so the detecting scans are, piece by piece, the integral of
    -ln(1 - PD(r)) dr / (v Delta), done here in closed form: u ln u - u with u = 1 - PD.
    Outside the zone (40 km) nothing counts, although PD there is 0.02.
    """
    ranges = _ranges_at(math.log10(5e-5))
    assert [round(ranges[p], 3) for p in (0.99, 0.5, 0.1, 0.01)] == [
        23.888, 30.224, 34.902, 41.239,
    ]  # fmt: skip
    speed, start_km, stop_km = 0.25, 40.0, 20.0

    def scans_between(r_a: float, r_b: float) -> float:
        """Closed-form detecting scans while closing from r_b to r_a (r_a < r_b)."""
        pd_a, pd_b = _pd(r_a, ranges), _pd(r_b, ranges)
        if math.isclose(pd_a, pd_b):
            return (r_b - r_a) * -math.log(1 - pd_a) / (speed * SCAN_S)
        u_a, u_b = 1 - pd_a, 1 - pd_b
        dr_du = (r_b - r_a) / (u_b - u_a)
        return -dr_du * (_u_log_u(u_b) - _u_log_u(u_a)) / (speed * SCAN_S)

    knots = [stop_km, ranges[0.99], ranges[0.5], ranges[0.1], start_km]
    expected = sum(scans_between(a, b) for a, b in itertools.pairwise(knots))
    # By hand, piece by piece: 0.12 + 0.65 + 4.08 + 7.16 (15.6 s at PD 0.99: 4.605 a look).
    assert expected == pytest.approx(12.079, abs=1e-3)

    t = np.arange(0.0, 80.0 + 1e-9, 0.02)
    north = -(start_km - speed * t)  # from 40 km south of the radar, flying north at it
    samples = TrackSamples(t, north, np.zeros_like(t), np.full_like(t, speed), np.zeros_like(t))
    radar = Radar(north_km=0.0, east_km=0.0, up_km=ALTITUDE_KM, engagement_radius_km=40.0)
    metrics = evaluate_track(samples, [radar], VEHICLE)
    assert metrics.expected_detections == pytest.approx(expected, rel=1e-4)
    assert metrics.detection_probability == pytest.approx(1 - math.exp(-expected), rel=1e-4)
    assert metrics.time_in_zones_s == pytest.approx(80.0)
    assert metrics.radars[0].max_pd == pytest.approx(0.99)
    assert metrics.radars[0].closest_horizontal_km == pytest.approx(stop_km)
    # Tail-on going away the same way (azimuth 180, the same s): the same scans.
    away = TrackSamples(t, -stop_km - speed * t, np.zeros_like(t), np.full_like(t, -speed),
                        np.zeros_like(t))  # fmt: skip
    assert evaluate_track(away, [radar], VEHICLE).expected_detections == pytest.approx(
        expected, rel=1e-4
    )
