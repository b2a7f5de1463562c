"""The vehicle as a live mission hears it: its state, and its flown track on the plan's clock.

:class:`VehicleFollower` folds every message on the link into the vehicle's state (the state
watcher hears every message, so nothing is lost while a mission is uploaded on the same link)
and records each position as a :class:`FlownPoint`: where it is in the plan's frame, and the
plan time the waypoint line it flies reads there (:mod:`service.live.progress`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.geodesy import geodetic_to_local
from planner.scenario import Origin
from planner.track import MAX_SAMPLE_SPACING_S, TrackSamples
from service.live.progress import plan_time_s
from service.mavlink.conversion import Waypoint
from service.mavlink.link import MavlinkError, MavlinkLink
from service.mavlink.vehicle_state import VehicleState, VehicleStateWatcher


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
class _Heard:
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


class VehicleFollower:
    """The vehicle's telemetry, folded into its state and its flown track.

    Parameters
    ----------
    link
        The link to the vehicle (its target set).
    origin
        The plan's origin (positions are kept in its local frame).
    waypoints, seqs
        The waypoint line the vehicle flies, as plan-time stations, and the item seq of each
        waypoint (:func:`service.mavlink.conversion.waypoint_seqs`): set again with
        :meth:`follow` when the mission in force changes.
    rate_hz
        The telemetry rate asked of the vehicle.
    """

    def __init__(
        self, link: MavlinkLink, origin: Origin, waypoints: Sequence[Waypoint], seqs: Sequence[int],
        rate_hz: float = 4.0,
    ) -> None:  # fmt: skip
        self.origin = origin
        self._flown: list[FlownPoint] = []
        # Positions heard and not yet in the plan's frame: converted together when the track is
        # read (one position alone took 640 us, 200 together 4 us each: at 40x the listener's
        # 200 positions a second took 13 % of a core one by one).
        self._pending: list[_Heard] = []
        self._lock = threading.Lock()
        self.follow(waypoints, seqs)
        self.watcher = VehicleStateWatcher(link, rate_hz=rate_hz, on_state=self._heard)

    def follow(self, waypoints: Sequence[Waypoint], seqs: Sequence[int]) -> None:
        """Read plan times off this waypoint line from now on (a new mission in force)."""
        self._waypoints, self._seqs = waypoints, seqs

    @property
    def state(self) -> VehicleState:
        """The vehicle's last state."""
        return self.watcher.state

    def _heard(self, msg: Any, state: VehicleState) -> None:
        """Keep each position with the waypoint line in force (the watcher has folded it in)."""
        if msg.get_type() != "GLOBAL_POSITION_INT" or state.current_seq is None:
            return
        assert state.lat_deg is not None and state.lon_deg is not None  # a position was folded
        heard = _Heard(
            time.monotonic(), state.lat_deg, state.lon_deg,
            (state.velocity_north_m_s or 0.0) / 1000.0,
            (state.velocity_east_m_s or 0.0) / 1000.0, state.current_seq, state.time_boot_s,
            self._waypoints, self._seqs,
        )  # fmt: skip
        with self._lock:
            self._pending.append(heard)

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

    def _placed(self, heard: Sequence[_Heard]) -> Iterator[FlownPoint]:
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

    def poll(self, duration_s: float) -> VehicleState:
        """Listen for ``duration_s`` (telemetry is recorded as it comes)."""
        return self.watcher.poll(duration_s)

    @contextmanager
    def listening(self) -> Iterator[None]:
        """Keep reading telemetry in a thread while the caller computes (not while it talks).

        Without it a re-plan's seconds of solving leave the telemetry queued in the socket, and
        the position the late check reads after the upload is as old as the solve: a vehicle
        already past the handover was once sent back to it (a 1.2 km loop, bench_live).
        """
        stop = threading.Event()

        def listen() -> None:
            while not stop.is_set():
                try:
                    self.watcher.poll(0.05)
                except MavlinkError:
                    return  # a silent vehicle: the upload after this finds out and says so

        thread = threading.Thread(target=listen, name="live-telemetry", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join(timeout=5.0)

    @property
    def plan_time_now_s(self) -> float | None:
        """The vehicle's plan time at its last position (None before one was heard)."""
        flown = self.flown
        return flown[-1].plan_time_s if flown else None

    def pace(self) -> float:
        """Mission seconds flown per wall second, over the last 10 wall seconds (1 if unknown)."""
        flown = self.flown
        recent = [p for p in flown if p.wall_s >= flown[-1].wall_s - 10.0] if flown else []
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
