"""Where the vehicle will be when a new plan takes over: the plan in force evaluated ahead.

A re-plan starts from the state the vehicle will be in at the handover time, not from where it
is: re-planning and uploading take time, and a plan that starts behind the vehicle would send
it back. The state is the plan in force's leg trajectory at that time (position and velocity,
the same boundary the legs already chain on), shifted by an offset: where the vehicle will be
instead (a live mission gives the point of the waypoint line it flies, a chord's sagitta off the
curve).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from planner.arrays import FloatArray
from planner.document import PlanDocument
from planner.track import TrackSamples


class HandoverError(ValueError):
    """A handover time outside the plan in force."""


@dataclass(frozen=True)
class HandoverState:
    """The vehicle's predicted state at the handover.

    Attributes
    ----------
    time_s
        Mission time of the handover.
    leg
        Index of the plan's leg flown then (its end is the route point ``leg + 1``).
    position_km
        Predicted (north, east), the offset included.
    velocity_km_s
        Predicted (north, east) velocity (the plan's).
    offset_km
        The offset added to the plan's position.
    """

    time_s: float
    leg: int
    position_km: tuple[float, float]
    velocity_km_s: tuple[float, float]
    offset_km: tuple[float, float] = (0.0, 0.0)

    @property
    def speed_km_s(self) -> float:
        """Predicted ground speed."""
        return math.hypot(*self.velocity_km_s)

    @property
    def first_leg_ahead(self) -> int:
        """Index of the first leg not yet begun at the handover (what an update may change)."""
        return self.leg + 1


def leg_at(plan: PlanDocument, time_s: float) -> int:
    """Return the index of the leg flown at mission time ``time_s``.

    Raises
    ------
    HandoverError
        For a time before the plan's start or at or after its end.
    """
    starts = [float(leg.samples.t_s[0]) for leg in plan.legs]
    end = float(plan.legs[-1].samples.t_s[-1])
    if not starts[0] <= time_s < end:
        raise HandoverError(
            f"handover time_s: got {time_s:.6g}, expected a mission time within the plan in "
            f"force [{starts[0]:.6g}, {end:.6g}) s"
        )
    return int(np.searchsorted(starts, time_s, side="right")) - 1


def first_leg_ahead(plan: PlanDocument, time_s: float) -> int:
    """Return the index of the first leg not yet begun at mission time ``time_s``.

    0 before the plan starts, ``len(plan.legs)`` once it has ended: the legs whose route points
    an update may still move (as :attr:`HandoverState.first_leg_ahead` at a handover).
    """
    if time_s < float(plan.legs[0].samples.t_s[0]):
        return 0
    try:
        return leg_at(plan, time_s) + 1
    except HandoverError:  # at or after the end
        return len(plan.legs)


def plan_offset_km(
    plan: PlanDocument, time_s: float, position_km: tuple[float, float]
) -> tuple[float, float]:
    """Return ``position_km`` minus the plan's position at mission time ``time_s``."""
    leg = plan.legs[leg_at(plan, time_s)]
    planned = leg.leg_trajectory().position_km(time_s)
    return float(position_km[0] - planned[0]), float(position_km[1] - planned[1])


def predict_handover(
    plan: PlanDocument, time_s: float, offset_km: tuple[float, float] = (0.0, 0.0)
) -> HandoverState:
    """Return the state at mission time ``time_s`` on the plan in force, shifted by ``offset_km``.

    Parameters
    ----------
    plan
        The plan in force.
    time_s
        The handover's mission time (within the plan).
    offset_km
        Where the vehicle will be then, from the plan's position (:func:`plan_offset_km`).
    """
    index = leg_at(plan, time_s)
    state = plan.legs[index].leg_trajectory().eval(np.array([time_s]))
    return HandoverState(
        time_s,
        index,
        (float(state.north_km[0] + offset_km[0]), float(state.east_km[0] + offset_km[1])),
        (float(state.velocity_north_km_s[0]), float(state.velocity_east_km_s[0])),
        offset_km,
    )


def point_beside(plan: PlanDocument, time_s: float, right_km: float) -> tuple[float, float]:
    """Return the point ``right_km`` to the right of the planned track at ``time_s`` (left < 0).

    Where a threat is put beside the plan in force (the pop-up radars of the tests and benches).
    """
    state = plan.legs[leg_at(plan, time_s)].leg_trajectory().eval(np.array([time_s]))
    heading = math.atan2(float(state.velocity_east_km_s[0]), float(state.velocity_north_km_s[0]))
    return (
        float(state.north_km[0]) - right_km * math.sin(heading),
        float(state.east_km[0]) + right_km * math.cos(heading),
    )


def distance_from_plan_in_force_m(
    flown: TrackSamples, before: PlanDocument, after: PlanDocument, handover_s: float
) -> FloatArray:
    """Return each flown sample's distance (m) from the plan in force around a splice.

    The plan in force is ``before`` up to ``handover_s`` and ``after`` from it, joined into one
    path; a vehicle that jumps or loops at the splice shows as a large distance.
    """
    old = before.track().between(-np.inf, handover_s)
    new = after.track().between(handover_s, np.inf)
    path = shapely.LineString(
        np.column_stack([
            np.concatenate([old.north_km, new.north_km]),
            np.concatenate([old.east_km, new.east_km]),
        ])
    )  # fmt: skip
    out: FloatArray = 1000.0 * shapely.distance(path, shapely.points(flown.north_km, flown.east_km))
    return out
