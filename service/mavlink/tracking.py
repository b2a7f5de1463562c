"""How a fixed-wing autopilot tracks the segment to its next waypoint: the L1 law.

ArduPilot's ``AP_L1_Control::update_waypoint`` aims at a point L1 = zeta T v / pi ahead on the
segment and demands a lateral acceleration of 4 zeta^2 v^2 sin(eta) / L1 toward it (eta: the
angle from the velocity to that point), so a turn onto a new segment is spread over about L1
(4 v at the defaults). The conversion cuts turns into waypoints finely enough for that
(:func:`service.mavlink.conversion.densify_turns`) and the mock vehicle flies by it.
"""

from __future__ import annotations

import math

#: ArduPlane's NAVL1_PERIOD and NAVL1_DAMPING defaults (PX4's L1 controller: 20 s and 0.75).
L1_PERIOD_S = 17.0
L1_DAMPING = 0.75


def l1_distance_m(
    speed_m_s: float, period_s: float = L1_PERIOD_S, damping: float = L1_DAMPING
) -> float:
    """Return the L1 distance at ``speed_m_s``: zeta T v / pi (0.3183099 zeta T v in the source)."""
    return damping * period_s * speed_m_s / math.pi


def l1_turn_rate_rad_s(
    speed_m_s: float, eta_rad: float, l1_m: float, damping: float = L1_DAMPING
) -> float:
    """Return the turn rate of the lateral acceleration 4 zeta^2 v^2 sin(eta) / L1.

    ``eta_rad`` is clamped to +-90 degrees, as the source clamps Nu; a bank limit applies after.
    """
    eta = max(-math.pi / 2, min(math.pi / 2, eta_rad))
    speed = max(speed_m_s, 0.1)
    return 4 * damping**2 * speed * math.sin(eta) / l1_m
