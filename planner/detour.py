"""Wasted flight outside the zones: each zone-free piece of a track against the shortest path.

Outside every engagement zone PD is 0, so only time counts there: a track's piece outside all
zones should be the shortest zone-free path between the piece's ends
(:func:`planner.zone_free.shortest_zone_free_path`). :func:`detour_report` measures each piece
(a maximal run of samples outside every zone) whose ends are at least ``min_span_km`` apart; a
ratio well over 1 is a poor local optimum of the solver (fig9's leg T1 -> W2 meandered at 1.47x).
"""

from __future__ import annotations

import numpy as np
from pydantic.dataclasses import dataclass as pydantic_dataclass

from planner.arrays import FloatArray
from planner.scenario import Radar
from planner.track import TrackSamples, resample_polyline
from planner.zone_free import (
    Disk,
    ZoneFreePath,
    inside_any,
    segment_clear,
    shortest_zone_free_path,
)

#: Pieces whose ends are closer than this (km) are not judged: a short piece between two zones
#: is shaped by the entries and exits, not by the time it takes.
MIN_SPAN_KM = 20.0


@pydantic_dataclass(frozen=True)
class DetourPiece:
    """One zone-free piece of a track: when, how long it was flown and how long it had to be."""

    start_s: float
    end_s: float
    flown_km: float
    shortest_km: float

    @property
    def ratio(self) -> float:
        """Flown length / shortest zone-free length (>= 1 up to sampling)."""
        return self.flown_km / self.shortest_km if self.shortest_km > 0 else 1.0


@pydantic_dataclass(frozen=True)
class DetourReport:
    """The zone-free pieces of a track that were judged (ends >= ``min_span_km`` apart)."""

    pieces: list[DetourPiece]
    min_span_km: float = MIN_SPAN_KM

    @property
    def worst_ratio(self) -> float:
        """The largest flown / shortest ratio (1.0 when no piece was judged)."""
        return max((piece.ratio for piece in self.pieces), default=1.0)


def _shortest(
    a: FloatArray, b: FloatArray, disks: list[Disk], bound_km: float
) -> ZoneFreePath | None:
    """Return the shortest zone-free path from a to b, known to be no longer than ``bound_km``."""
    return shortest_zone_free_path(
        (float(a[0]), float(a[1])), (float(b[0]), float(b[1])), disks, bound_km=bound_km
    )


def zone_disks(radars: list[Radar]) -> list[Disk]:
    """Return the radars' engagement zones as disks."""
    return [Disk(r.north_km, r.east_km, r.engagement_radius_km) for r in radars]


def detour_report(
    samples: TrackSamples, radars: list[Radar], min_span_km: float = MIN_SPAN_KM
) -> DetourReport:
    """Measure every zone-free piece of ``samples`` with ends ``min_span_km`` or more apart."""
    points = np.column_stack([samples.north_km, samples.east_km])
    disks = zone_disks(radars)
    outside = ~inside_any(points, disks, slack_km=0.0)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], outside.astype(int), [0]])))
    pieces: list[DetourPiece] = []
    for first, stop in zip(edges[::2], edges[1::2], strict=True):
        a, b = points[first], points[stop - 1]
        if np.hypot(*(b - a)) < min_span_km:
            continue
        flown = float(np.sum(np.hypot(*np.diff(points[first:stop], axis=0).T)))
        path = _shortest(a, b, disks, flown)
        if path is None:  # the ends graze a zone within sampling: nothing to compare with
            continue
        pieces.append(
            DetourPiece(
                float(samples.t_s[first]), float(samples.t_s[stop - 1]), flown, path.length_km
            )
        )
    return DetourReport(pieces, min_span_km)


def _heading(samples: TrackSamples, i: int) -> FloatArray:
    """Return the unit direction of flight at sample ``i``."""
    v = np.array([samples.velocity_north_km_s[i], samples.velocity_east_km_s[i]])
    out: FloatArray = v / max(float(np.hypot(*v)), 1e-12)
    return out


def _lead(
    point: FloatArray, direction: FloatArray, lead_km: float, disks: list[Disk]
) -> FloatArray:
    """Return the point ``lead_km`` along ``direction``, the lead halved until outside the zones."""
    for _ in range(6):
        ahead = point + lead_km * direction
        if lead_km <= 0 or not inside_any(ahead[None, :], disks, slack_km=0.0)[0]:
            return ahead if lead_km > 0 else point
        lead_km /= 2
    return point


def _piece(samples: TrackSamples, first: int, stop: int, shift_s: float) -> TrackSamples:
    """Return samples ``first:stop``, their times moved earlier by ``shift_s``."""
    return TrackSamples(
        samples.t_s[first:stop] - shift_s,
        samples.north_km[first:stop],
        samples.east_km[first:stop],
        samples.velocity_north_km_s[first:stop],
        samples.velocity_east_km_s[first:stop],
    )


def straightened_samples(
    samples: TrackSamples,
    report: DetourReport,
    radars: list[Radar],
    limit: float,
    speed_km_s: float,
    lead_km: float,
) -> TrackSamples | None:
    """Return ``samples`` with each piece flown over ``limit`` x its shortest path replaced.

    The replacement is that path between lead points ``lead_km`` out along the track's own exit
    and entry headings, flown at ``speed_km_s``; what follows it is moved earlier by the time
    saved. None when no piece is over the limit.
    """
    disks = zone_disks(radars)
    t = samples.t_s
    parts: list[TrackSamples] = []
    cursor, shift = 0, 0.0
    for piece in sorted(report.pieces, key=lambda p: p.start_s):
        if piece.ratio <= limit:
            continue
        first, last = int(np.searchsorted(t, piece.start_s)), int(np.searchsorted(t, piece.end_s))
        a = np.array([samples.north_km[first], samples.east_km[first]])
        b = np.array([samples.north_km[last], samples.east_km[last]])
        # Keep the way the track leaves and enters the zones (tail-out, nose-in): the new piece
        # leaves a along the track's heading there and arrives at b along its heading, over a
        # lead of ``lead_km`` each (shortened where the lead would enter a zone).
        a_lead = _lead(a, _heading(samples, first), lead_km if first > 0 else 0.0, disks)
        b_lead = _lead(b, -_heading(samples, last), lead_km if last < t.size - 1 else 0.0, disks)
        path = _shortest(a_lead, b_lead, disks, piece.flown_km)
        if path is None:
            continue
        parts.append(_piece(samples, cursor, first, shift))
        corners = np.array([a, *path.points_km, b])
        distinct = np.concatenate([[True], np.hypot(*np.diff(corners, axis=0).T) > 1e-9])
        straight = resample_polyline(
            [(float(n), float(e)) for n, e in corners[distinct]],
            speed_km_s,
            float(t[first]) - shift,
        )
        parts.append(straight)
        shift += float(t[last] - t[first]) - float(straight.t_s[-1] - straight.t_s[0])
        cursor = last + 1
    if not parts:
        return None
    parts.append(_piece(samples, cursor, t.size, shift))
    return TrackSamples.concatenate([p for p in parts if p.t_s.size])


def zone_free_flight(
    start_km: tuple[float, float],
    heading: tuple[float, float] | None,
    end_km: tuple[float, float],
    radars: list[Radar],
    speed_km_s: float,
    lead_km: float,
    t0_s: float = 0.0,
    clearance_km: float = 0.0,
) -> TrackSamples | None:
    """Return the shortest zone-free flight from ``start_km`` to ``end_km`` at ``speed_km_s``.

    The zones are widened by ``clearance_km`` (where that leaves the ends outside them).

    With an initial ``heading`` (a unit vector) the flight first leads ``lead_km`` along it (as
    :func:`straightened_samples` does), so a spline fitted to it leaves the start the way the
    aircraft flies. None when the straight line already enters no zone (the straight start is
    this flight) or no zone-free flight exists (an end inside a zone, or a wall of zones).
    """
    a, b = np.asarray(start_km, dtype=float), np.asarray(end_km, dtype=float)
    disks = zone_disks(radars)
    wide = [Disk(d.north_km, d.east_km, d.radius_km + clearance_km) for d in disks]
    if not inside_any(np.array([a, b]), wide, slack_km=0.0).any():
        disks = wide
    if segment_clear(a, b, disks):
        return None
    lead = a if heading is None else _lead(a, np.asarray(heading, dtype=float), lead_km, disks)
    path = shortest_zone_free_path((float(lead[0]), float(lead[1])), end_km, disks)
    if path is None:
        return None
    corners = np.array([a, *path.points_km, b])
    distinct = np.concatenate([[True], np.hypot(*np.diff(corners, axis=0).T) > 1e-9])
    return resample_polyline([(float(n), float(e)) for n, e in corners[distinct]], speed_km_s, t0_s)
