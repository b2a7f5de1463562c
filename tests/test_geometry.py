"""Azimuth, elevation and ranges (Eq. 14) on numpy and CasADi."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from planner.geometry import radar_geometry
from planner.track import turn_then_straight


@pytest.mark.parametrize(
    ("radar_ne", "velocity_ne", "azimuth_deg"),
    [
        ((10.0, 0.0), (1.0, 0.0), 0.0),  # nose-on
        ((-10.0, 0.0), (1.0, 0.0), 180.0),  # tail-on
        ((0.0, 10.0), (1.0, 0.0), 90.0),  # radar on the right wing: clockwise positive
        ((0.0, -10.0), (1.0, 0.0), -90.0),
        ((10.0, 10.0), (0.0, 1.0), -45.0),  # heading east, radar north-east: 45 deg to the left
    ],
)
def test_azimuth_conventions(
    radar_ne: tuple[float, float], velocity_ne: tuple[float, float], azimuth_deg: float
) -> None:
    g = radar_geometry(
        0.0, 0.0, 12.0, velocity_ne[0], velocity_ne[1], radar_ne[0], radar_ne[1], 0.0
    )
    assert abs(np.degrees(g.azimuth_rad)) == pytest.approx(abs(azimuth_deg), abs=1e-12)
    if abs(azimuth_deg) not in (0.0, 180.0):
        assert np.degrees(g.azimuth_rad) == pytest.approx(azimuth_deg, abs=1e-12)


def test_elevation_and_ranges_for_ground_radar() -> None:
    g = radar_geometry(0.0, 0.0, 12.0, 1.0, 0.0, 12.0, 0.0, 0.0)
    assert np.degrees(g.elevation_rad) == pytest.approx(-45.0, abs=1e-12)
    assert g.horizontal_range_km == pytest.approx(12.0)
    assert g.slant_range_km == pytest.approx(12.0 * np.sqrt(2))


def test_speed_does_not_change_the_angles(rng: np.random.Generator) -> None:
    n, e, vn, ve, rn, re = rng.normal(size=(6, 50)) * 30
    a = radar_geometry(n, e, 12.0, vn, ve, rn, re)
    b = radar_geometry(n, e, 12.0, 7.3 * vn, 7.3 * ve, rn, re)
    np.testing.assert_allclose(a.azimuth_rad, b.azimuth_rad, atol=1e-12)


def test_casadi_matches_numpy_and_its_jacobian_matches_finite_differences(
    rng: np.random.Generator,
) -> None:
    x = ca.SX.sym("x", 5)  # n, e, vn, ve, with the radar fixed
    g = radar_geometry(x[0], x[1], 12.0, x[2], x[3], x[4], 3.0, 0.0)
    out = ca.vertcat(g.azimuth_rad, g.elevation_rad, g.slant_range_km, g.horizontal_range_km)
    f = ca.Function("f", [x], [out, ca.jacobian(out, x)])
    for _ in range(20):
        p = rng.normal(size=5) * [40, 40, 0.2, 0.2, 40]
        value, jac = (np.array(v) for v in f(p))
        ref = radar_geometry(p[0], p[1], 12.0, p[2], p[3], p[4], 3.0, 0.0)
        expected = [ref.azimuth_rad, ref.elevation_rad, ref.slant_range_km, ref.horizontal_range_km]
        np.testing.assert_allclose(value.ravel(), expected, rtol=1e-12, atol=1e-12)
        h = 1e-6
        for j in range(5):
            dp = np.zeros(5)
            dp[j] = h * max(1.0, abs(p[j]))
            up, down = (
                radar_geometry(q[0], q[1], 12.0, q[2], q[3], q[4], 3.0, 0.0)
                for q in (p + dp, p - dp)
            )
            fd = (
                np.array(
                    [up.azimuth_rad, up.elevation_rad, up.slant_range_km, up.horizontal_range_km]
                )
                - np.array(
                    [
                        down.azimuth_rad,
                        down.elevation_rad,
                        down.slant_range_km,
                        down.horizontal_range_km,
                    ]
                )
            ) / (2 * dp[j])
            np.testing.assert_allclose(jac[:, j], fd, rtol=1e-6, atol=1e-8)


def test_turn_then_straight_is_the_tangent_path() -> None:
    """Heading north at the origin, end 20 km west: a left turn of pi - acos(R / d) about the
    centre 5 km west, then the tangent of length sqrt(d^2 - R^2) (d = 15 km from the centre)."""
    radius, speed = 5.0, 0.25
    flight = turn_then_straight((0.0, 0.0), 0.0, (0.0, -20.0), radius, speed)
    d = 15.0
    length = radius * (math.pi - math.acos(radius / d)) + math.sqrt(d**2 - radius**2)
    assert flight.t_s[-1] == pytest.approx(length / speed, rel=1e-9)
    assert (flight.north_km[-1], flight.east_km[-1]) == pytest.approx((0.0, -20.0), abs=1e-9)
    assert flight.heading_rad[0] == pytest.approx(0.0, abs=1e-12)
    assert np.all(np.diff(flight.t_s) <= 1.0 + 1e-12)
    np.testing.assert_allclose(flight.speed_km_s, speed, rtol=1e-12)
    # Positions agree with the velocities (central differences) and stay on the arc's circle
    # during the turn: the path is flown as sampled.
    p = np.column_stack([flight.north_km, flight.east_km])
    v = np.column_stack([flight.velocity_north_km_s, flight.velocity_east_km_s])
    turn_s = radius * (math.pi - math.acos(radius / d)) / speed
    on_arc = flight.t_s < turn_s
    dt = (flight.t_s[2:] - flight.t_s[:-2])[:, None]
    # Central differences on the arc are short by (v / R)^2 / 6 = 4e-4 of the speed; the one
    # difference that straddles the end of the turn is left out.
    same_piece = on_arc[2:] == on_arc[:-2]
    np.testing.assert_allclose(
        ((p[2:] - p[:-2]) / dt)[same_piece], v[1:-1][same_piece], atol=1.5e-4
    )
    np.testing.assert_allclose(np.hypot(p[on_arc, 0], p[on_arc, 1] + radius), radius, atol=1e-9)


def test_turn_then_straight_is_the_straight_line_when_the_end_is_ahead() -> None:
    flight = turn_then_straight((0.0, 0.0), math.radians(45.0), (10.0, 10.0), 5.0, 0.25)
    assert flight.t_s[-1] == pytest.approx(math.hypot(10, 10) / 0.25, rel=1e-12)
    np.testing.assert_allclose(flight.heading_rad, math.radians(45.0), atol=1e-12)


def test_curvature_of_a_circle_with_a_stationary_start_is_one_over_its_radius() -> None:
    """A flown track sits still before take-off: those samples add no path and no curvature.

    Reference: a circle of radius 2 km has curvature 0.5 per km everywhere.
    """
    from planner.track import TrackSamples, curvature_per_km

    t = np.arange(0.0, 60.0, 0.5)
    angle = 0.01 * t  # 0.02 km/s along a 2 km circle
    north, east = 2.0 * np.sin(angle), 2.0 * (1 - np.cos(angle))
    v_n, v_e = 0.02 * np.cos(angle), 0.02 * np.sin(angle)
    still = 10  # ten samples on the ground at the start, not moving
    samples = TrackSamples(
        np.concatenate([t[:still] - 5.0 - t[still], t]),
        np.concatenate([np.zeros(still), north]),
        np.concatenate([np.zeros(still), east]),
        np.concatenate([np.zeros(still), v_n]),
        np.concatenate([np.zeros(still), v_e]),
    )
    curvature = curvature_per_km(samples)
    assert np.all(np.isfinite(curvature))
    np.testing.assert_allclose(curvature[still + 1 : -1], 0.5, rtol=1e-3)
