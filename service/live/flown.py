"""A live mission's flown track as the store keeps it: restored at start-up, written in batches.

Positions are timed by the monotonic clock while a process follows the vehicle, and by the wall
clock in the store, so that the next process (its own monotonic clock) reads them back in order.
Where a process began to hear the vehicle after another, or after a lost link, the track has a
gap: those of earlier processes come from the state they stored, this process's from where each
of its links began.
"""

from __future__ import annotations

import time
from dataclasses import astuple
from typing import Any

from service.live.flown_track import FlownPoint
from service.store import FlownRow, Store


def _flown_row(point: FlownPoint, wall_to_epoch_s: float) -> FlownRow:
    """Return a position as stored: its fields in order, on the wall clock (not monotonic)."""
    wall_s, *rest = astuple(point)
    return (wall_s + wall_to_epoch_s, *rest)


def _flown_point(row: FlownRow, wall_to_epoch_s: float) -> FlownPoint:
    """Return the position a stored row holds (the inverse of :func:`_flown_row`)."""
    wall_s, plan_time_s, north_km, east_km, north_km_s, east_km_s, seq, vehicle_time_s = row
    return FlownPoint(
        wall_s - wall_to_epoch_s, plan_time_s, north_km, east_km, north_km_s, east_km_s,
        int(seq), vehicle_time_s,
    )  # fmt: skip


class FlownLog:
    """The flown track of live mission ``mission_id`` in ``store``.

    Parameters
    ----------
    store, mission_id
        Where the track is kept.
    stored_state
        The mission's state as last stored (the gaps earlier processes found are in it).
    """

    def __init__(self, store: Store, mission_id: str, stored_state: dict[str, Any]) -> None:
        self.store, self.mission_id = store, mission_id
        self._wall_to_epoch_s = time.time() - time.monotonic()
        self._written = 0
        #: Where this process's links' positions begin in the track (a gap before each).
        self._resumes: list[int] = []
        self._earlier_gaps_s: list[list[float]] = list(
            stored_state.get("link", {}).get("gaps_s", [])
        )

    def restore(self) -> list[FlownPoint]:
        """Return the positions stored so far, on this process's clock."""
        flown = [
            _flown_point(r, self._wall_to_epoch_s) for r in self.store.flown_of(self.mission_id)
        ]
        self._written = len(flown)
        return flown

    def resume(self, flown: list[FlownPoint]) -> None:
        """Note that a link begins hearing the vehicle after the positions in ``flown``."""
        self._resumes.append(len(flown))

    def write(self, flown: list[FlownPoint]) -> None:
        """Store the positions of ``flown`` not written yet."""
        new = flown[self._written :]
        self.store.append_flown(
            self.mission_id, [_flown_row(p, self._wall_to_epoch_s) for p in new]
        )
        self._written += len(new)

    def gaps_s(self, flown: list[FlownPoint]) -> list[list[float]]:
        """Return the mission times no position was heard over (the service down, a lost link).

        Those of earlier processes first, as they stored them in the state.
        """
        return self._earlier_gaps_s + [
            [flown[i - 1].plan_time_s, flown[i].plan_time_s]
            for i in self._resumes
            if 0 < i < len(flown)
        ]
