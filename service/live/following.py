"""The vehicle as a live mission hears it: its state, and each position for its flown track.

:class:`VehicleFollower` folds every message on the link into the vehicle's state (the state
watcher hears every message, so nothing is lost while a mission is uploaded on the same link)
and keeps each position, with the waypoint line in force then, in the mission's
:class:`~service.live.flown_track.FlownTrack`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from planner.scenario import Origin
from service.live.flown_track import FlownTrack, HeardPosition
from service.mavlink.conversion import Waypoint
from service.mavlink.link import MavlinkError, MavlinkLink
from service.mavlink.vehicle_state import VehicleState, VehicleStateWatcher


class VehicleFollower:
    """The vehicle's telemetry, folded into its state and its flown track.

    Parameters
    ----------
    link
        The link to the vehicle (its target set).
    origin
        The plan's origin (the track is kept in its local frame).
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
        #: Every position heard, on the plan's clock.
        self.track = FlownTrack(origin)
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
        position = HeardPosition(
            time.monotonic(), state.lat_deg, state.lon_deg,
            (state.velocity_north_m_s or 0.0) / 1000.0,
            (state.velocity_east_m_s or 0.0) / 1000.0, state.current_seq, state.time_boot_s,
            self._waypoints, self._seqs,
        )  # fmt: skip
        self.track.heard(position)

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
