"""What the vehicle says it can fly, read from its parameters, held against a plan before upload.

An autopilot accepts any mission (ArduPlane took 12 km and 250 m/s items from a plane that flies
30 m/s), so lowobs checks: the plan's flown speeds against the airspeed limits and the bank its
tightest turn needs at its top speed against the roll limit. The planned speeds are ground speeds;
with the airspeeds the mission commands for the reported wind beside them, both must fit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import scipy.constants

from service.mavlink.items import Profile
from service.mavlink.link import LinkTimeoutError, MavlinkError, MavlinkLink

if TYPE_CHECKING:  # the mock reads ENVELOPE_PARAMETERS without the planner's NLP stack
    from planner.document import PlanDocument

GRAVITY_M_S2: float = scipy.constants.g  # standard gravity, 9.80665


@dataclass(frozen=True)
class EnvelopeParameters:
    """The names of one autopilot's limits (checked on ArduPlane SITL for ArduPilot)."""

    airspeed_min: str
    airspeed_max: str
    roll_limit_deg: str


#: Per profile. PX4's fixed-wing names from its parameter reference (FW_R_LIM in degrees).
ENVELOPE_PARAMETERS: dict[Profile, EnvelopeParameters] = {
    "ardupilot": EnvelopeParameters("AIRSPEED_MIN", "AIRSPEED_MAX", "ROLL_LIMIT_DEG"),
    "px4": EnvelopeParameters("FW_AIRSPD_MIN", "FW_AIRSPD_MAX", "FW_R_LIM"),
}


class EnvelopeError(MavlinkError):
    """The plan asks more of the vehicle than its parameters allow (nothing was uploaded)."""


@dataclass(frozen=True)
class Envelope:
    """A vehicle's limits as its parameters state them."""

    profile: Profile
    airspeed_min_m_s: float
    airspeed_max_m_s: float
    roll_limit_deg: float

    def problems(self, plan: PlanDocument, airspeeds_m_s: Sequence[float] = ()) -> list[str]:
        """Return what in ``plan`` this vehicle cannot fly, each naming the parameter.

        ``airspeeds_m_s``: the airspeeds the mission commands (for the wind at upload); the
        plan's ground speeds stand for them when none are given (still air).
        """
        names = ENVELOPE_PARAMETERS[self.profile]
        flown = plan.metrics
        fastest, slowest = 1000.0 * flown.speed_max_km_s, 1000.0 * flown.speed_min_km_s
        if airspeeds_m_s:
            fastest, slowest = max(fastest, *airspeeds_m_s), min(slowest, *airspeeds_m_s)
        radius_m = 1000.0 * plan.scenario.vehicle.min_turn_radius_km
        bank_deg = math.degrees(math.atan(fastest**2 / (GRAVITY_M_S2 * radius_m)))
        problems = []
        if fastest > self.airspeed_max_m_s:
            problems.append(
                f"{names.airspeed_max}: the vehicle flies at most {self.airspeed_max_m_s:g} m/s, "
                f"the plan flies up to {fastest:.1f} m/s"
            )
        if slowest < self.airspeed_min_m_s:
            problems.append(
                f"{names.airspeed_min}: the vehicle flies at least {self.airspeed_min_m_s:g} m/s, "
                f"the plan flies down to {slowest:.1f} m/s"
            )
        if bank_deg > self.roll_limit_deg:
            problems.append(
                f"{names.roll_limit_deg}: the vehicle banks at most {self.roll_limit_deg:g} deg, "
                f"the plan's {radius_m:.0f} m turns at {fastest:.1f} m/s need {bank_deg:.1f} deg"
            )
        return problems

    def check(self, plan: PlanDocument, airspeeds_m_s: Sequence[float] = ()) -> None:
        """Raise :class:`EnvelopeError` if the vehicle cannot fly ``plan``."""
        problems = self.problems(plan, airspeeds_m_s)
        if problems:
            raise EnvelopeError(
                "plan outside the vehicle's envelope: "
                + "; ".join(problems)
                + " (upload with the envelope check off to send it anyway)"
            )


def read_parameter(link: MavlinkLink, name: str, timeout_s: float = 0.75, tries: int = 6) -> float:
    """Return one parameter's value (PARAM_REQUEST_READ by name, the answer matched by name).

    Six tries, as the mission protocol's first send and 5 retries: through a radio losing 20 %
    each way a try fails 36 % of the time, and 3 tries left 5 % of the reads failing (a live
    mission's start was refused so in CI); 6 leave 0.2 %, and a vehicle without the parameter
    is still told apart in 4.5 s.

    Raises
    ------
    EnvelopeError
        If the vehicle does not answer with that parameter (it has none of that name).
    """
    for _ in range(tries):
        link.send("param_request_read", link.target_system, link.target_component,
                  name.encode(), -1)  # fmt: skip
        try:
            while True:
                msg = link.recv(["PARAM_VALUE"], timeout_s)
                if str(msg.param_id).rstrip("\x00") == name:
                    return float(msg.param_value)
        except LinkTimeoutError:
            continue
    raise EnvelopeError(
        f"{name}: the vehicle did not report this parameter in {tries} tries of {timeout_s} s "
        "(expected it of this autopilot; upload with the envelope check off to skip it)"
    )


def read_envelope(link: MavlinkLink, profile: Profile) -> Envelope:
    """Read the limits of the vehicle on ``link`` (an autopilot of ``profile``)."""
    names = ENVELOPE_PARAMETERS[profile]
    return Envelope(
        profile,
        read_parameter(link, names.airspeed_min),
        read_parameter(link, names.airspeed_max),
        read_parameter(link, names.roll_limit_deg),
    )
