"""The mock's flight model on its own: kinematics without sockets or threads."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.mavlink.envelope import GRAVITY_M_S2
from sitl_mock.flight import AirframeLimits, FixedWingModel, L1Guidance


def _fly(model: FixedWingModel, target: np.ndarray, dt: float, steps: int) -> list[float]:
    headings = [model.heading_rad]
    for _ in range(steps):
        if model.step(dt, target, 1000.0, 30.0):
            break
        headings.append(model.heading_rad)
    return headings


def test_a_turn_is_flown_at_the_bank_limit_and_no_faster() -> None:
    limits = AirframeLimits(max_bank_deg=45.0, max_accel_m_s2=5.0)
    model = FixedWingModel(limits, speed_m_s=100.0)
    model.reset(heading_rad=0.0, alt_m=1000.0)
    # A waypoint behind and to the right: the aircraft must turn about 180 degrees.
    headings = _fly(model, np.array([-5000.0, 3000.0]), dt=0.2, steps=50)
    rates = np.abs(np.diff(headings)) / 0.2
    assert GRAVITY_M_S2 == 9.80665
    expected = 9.80665 * math.tan(math.radians(45.0)) / 100.0  # g tan(phi) / v
    assert rates.max() == pytest.approx(expected, rel=1e-9)
    assert math.degrees(model.bank_rad) == pytest.approx(45.0, abs=1e-6)
    assert model.heading_rad > 0  # turned right, toward the target


def test_speed_follows_the_command_within_the_acceleration_limit() -> None:
    model = FixedWingModel(AirframeLimits(max_accel_m_s2=2.0), speed_m_s=50.0)
    model.reset(heading_rad=0.0, alt_m=100.0)
    model.commanded_speed_m_s = 60.0
    far = np.array([1e6, 0.0])
    for _ in range(10):
        model.step(0.5, far, 100.0, 30.0)
    assert model.speed_m_s == pytest.approx(60.0)  # 10 m/s at 2 m/s^2 takes 5 s
    model.commanded_speed_m_s = 40.0
    model.step(0.5, far, 100.0, 30.0)
    assert model.speed_m_s == pytest.approx(59.0)


def test_a_straight_segment_is_tracked_and_its_waypoint_reached() -> None:
    model = FixedWingModel(AirframeLimits(), speed_m_s=50.0)
    model.reset(heading_rad=math.radians(30.0), alt_m=100.0)  # off the segment's direction
    target = np.array([3000.0, 0.0])
    steps = 0
    while not model.step(0.2, target, 120.0, 30.0):
        steps += 1
        assert steps < 2000
    assert float(np.hypot(*(model.position_m - target))) < 60.0
    assert model.alt_m == 120.0 and model.sim_time_s == pytest.approx(0.2 * (steps + 1))
    assert model.segment_start_m is target  # the next segment starts at this waypoint


def test_the_turn_onto_a_segment_follows_the_l1_law() -> None:
    """ArduPilot's AP_L1_Control: a = 4 zeta^2 v^2 sin(eta) / L1, L1 = zeta T v / pi.

    Worked by hand for v = 100 m/s, T = 17 s, zeta = 0.75: L1 = 405.8 m, so 10 degrees off
    the line to the L1 point turns at 4 * 0.5625 * 100 * sin(10 deg) / 405.8 = 0.0963 rad/s,
    below the 60 degree bank limit's 0.170 rad/s.
    """
    guidance = L1Guidance(period_s=17.0, damping=0.75)
    assert guidance.distance_m(100.0) == pytest.approx(0.3183099 * 0.75 * 17.0 * 100.0, rel=1e-6)
    assert guidance.turn_rate_rad_s(100.0, math.radians(10.0)) == pytest.approx(0.09628, rel=1e-3)
    assert guidance.turn_rate_rad_s(100.0, math.radians(170.0)) == pytest.approx(
        4 * 0.5625 * 100.0 / guidance.distance_m(100.0)  # eta clamped to 90 degrees
    )
    # Flown: 100 m to the left of a long segment, parallel to it. The cross-track error decays
    # as a damped second-order system (zeta 0.75: about 3 % overshoot), never at the bank limit.
    model = FixedWingModel(AirframeLimits(max_bank_deg=60.0), 100.0, guidance=guidance)
    model.reset(heading_rad=0.0, alt_m=100.0)
    model.position_m = np.array([0.0, -100.0])
    model.segment_start_m = np.array([0.0, 0.0])
    target = np.array([1e6, 0.0])
    # The first step: the L1 point is L1 ahead on the line, eta = atan(100 / L1) = 13.84 deg,
    # so 0.1326 rad/s and a bank of atan(0.1326 * 100 / g) = 53.5 deg.
    model.step(0.05, target, 100.0, 30.0)
    eta = math.atan2(100.0, guidance.distance_m(100.0))
    rate = 4 * 0.75**2 * 100.0 * math.sin(eta) / guidance.distance_m(100.0)
    assert math.degrees(model.bank_rad) == pytest.approx(
        math.degrees(math.atan(rate * 100.0 / GRAVITY_M_S2)), rel=1e-6
    )
    assert model.heading_rad == pytest.approx(rate * 0.05, rel=1e-6)
    cross = []
    for _ in range(int(4 * 17.0 / 0.05)):
        model.step(0.05, target, 100.0, 30.0)
        cross.append(float(model.position_m[1]))
        assert abs(model.bank_rad) < math.radians(60.0) - 1e-6
    assert max(cross) < 10.0  # overshoot past the line, m
    assert abs(cross[-1]) < 2.0  # settled within four periods
