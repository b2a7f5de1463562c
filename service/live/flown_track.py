"""A live mission's flown track: every position heard, on the plan's clock and in its frame.

A position is kept as heard, with the waypoint line in force then, and placed in the plan's
frame when the track is read: together, since one position alone took 640 us to convert and 200
together 4 us each (at 40x the listener's 200 positions a second took 13 % of a core one by one).
Its plan time is read off the line it flew (:mod:`service.live.progress`).
"""

from __future__ import annotations

import bisect
import math
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from planner.geodesy import geodetic_to_local
from planner.scenario import Origin
from planner.track import MAX_SAMPLE_SPACING_S, TrackSamples
from service.live.progress import plan_time_s
from service.mavlink.conversion import Waypoint


@dataclass(frozen=True)
class FlownPoint:
    """One telemetry position, in the plan's frame and on its clock."""

    wall_s: float
    plan_time_s: float
    north_km: float
    east_km: float
    velocity_north_km_s: float
    velocity_east_km_s: float
    current_seq: int
    #: The vehicle's own clock (GLOBAL_POSITION_INT's time since boot), None where not sent.
    vehicle_time_s: float | None = None


@dataclass(frozen=True)
class HeardPosition:
    """One GLOBAL_POSITION_INT as heard, with the waypoint line in force then."""

    wall_s: float
    lat_deg: float
    lon_deg: float
    velocity_north_km_s: float
    velocity_east_km_s: float
    current_seq: int
    vehicle_time_s: float | None
    waypoints: Sequence[Waypoint]
    seqs: Sequence[int]


class FlownTrack:
    """Every position heard from one vehicle, on the plan's clock (thread-safe).

    Parameters
    ----------
    origin
        The plan's origin (positions are kept in its local frame).
    """

    def __init__(self, origin: Origin) -> None:
        self.origin = origin
        self._flown: list[FlownPoint] = []
        self._pending: list[HeardPosition] = []  # heard, not yet in the plan's frame
        self._lock = threading.Lock()

    def heard(self, position: HeardPosition) -> None:
        """Keep one position as heard (placed in the plan's frame when the track is read)."""
        with self._lock:
            self._pending.append(position)

    @property
    def flown(self) -> list[FlownPoint]:
        """Every position heard, in the plan's frame and on its clock, oldest first."""
        with self._lock:
            pending, self._pending = self._pending, []
            if pending:
                self._flown.extend(self._placed(pending))
            return self._flown

    @flown.setter
    def flown(self, points: list[FlownPoint]) -> None:
        with self._lock:
            self._flown = list(points)

    def _placed(self, heard: Sequence[HeardPosition]) -> Iterator[FlownPoint]:
        """Return the positions ``heard`` in the plan's frame, on the clock of their line."""
        north, east, _ = geodetic_to_local(
            self.origin, [h.lat_deg for h in heard], [h.lon_deg for h in heard]
        )
        for h, n, e in zip(heard, north.tolist(), east.tolist(), strict=True):
            t = plan_time_s(h.waypoints, h.seqs, h.current_seq, n, e)
            yield FlownPoint(
                h.wall_s, t, n, e, h.velocity_north_km_s, h.velocity_east_km_s, h.current_seq,
                h.vehicle_time_s,
            )  # fmt: skip

    @property
    def plan_time_now_s(self) -> float | None:
        """The vehicle's plan time at its last position (None before one was heard)."""
        flown = self.flown
        return flown[-1].plan_time_s if flown else None

    def pace(self) -> float:
        """Mission seconds flown per wall second, over the last 10 wall seconds (1 if unknown)."""
        flown = self.flown
        # Positions are kept in the order heard, so the last 10 s are a slice (a long flight
        # at 5 Hz holds 18,000).
        first = (
            bisect.bisect_left(flown, flown[-1].wall_s - 10.0, key=lambda p: p.wall_s)
            if flown
            else 0
        )
        recent = flown[first:]
        if len(recent) < 2 or recent[-1].wall_s - recent[0].wall_s < 0.5:
            return 1.0
        rate = (recent[-1].plan_time_s - recent[0].plan_time_s) / (
            recent[-1].wall_s - recent[0].wall_s
        )
        return max(rate, 1e-3)

    def flown_track(self, since_s: float = -math.inf) -> TrackSamples:
        """Return the flown positions on the plan's clock, at most 1 s apart (for the evaluator)."""
        points = sorted((p for p in self.flown if p.plan_time_s >= since_s), key=lambda p: p.wall_s)
        if len(points) < 2:
            raise ValueError("flown: fewer than 2 positions heard")
        # The clock is set where the vehicle starts along the plan (the last position still at
        # the first one's plan time): a take-off and the climb out to the base before it come
        # out at negative times, not as a delay of the whole mission (ArduPlane SITL: 70 s).
        moved = next((i for i, p in enumerate(points) if p.plan_time_s > points[0].plan_time_s), 1)
        anchor = points[moved - 1]
        clock = [p.vehicle_time_s for p in points]
        if all(c is not None for c in clock) and bool(np.all(np.diff(np.array(clock)) >= 0)):
            # The vehicle's own clock spaces the samples: the mission's seconds as flown, at
            # any time scale, through a loiter, across a gap in the telemetry.
            assert anchor.vehicle_time_s is not None
            t = np.array(clock) - anchor.vehicle_time_s + anchor.plan_time_s
        else:  # no clock, or it was reset (a reboot): wall time at the measured pace
            wall = np.array([p.wall_s for p in points])
            t = (wall - anchor.wall_s) * self.pace() + anchor.plan_time_s
        grid = np.arange(t[0], t[-1], MAX_SAMPLE_SPACING_S / 2)
        values = [
            np.interp(grid, t, [getattr(p, k) for p in points])
            for k in ("north_km", "east_km", "velocity_north_km_s", "velocity_east_km_s")
        ]
        return TrackSamples(grid, *values)
