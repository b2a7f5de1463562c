"""A flight sampled in time, and the simple flights every leg is compared with.

:class:`TrackSamples` is what the planner produces and what the reference evaluator scores (in
:mod:`planner.evaluation`); :func:`resample_polyline` flies a waypoint route at constant speed
and :func:`turn_then_straight` the shortest flyable path from a heading to a point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import brentq

from planner.arrays import BoolArray, FloatArray

#: Samples must be this close in time for a score to be comparable (README: reference evaluator).
MAX_SAMPLE_SPACING_S = 1.0


@dataclass(frozen=True)
class TrackSamples:
    """A flight sampled in time (all arrays of one length, ``t_s`` ascending)."""

    t_s: FloatArray
    north_km: FloatArray
    east_km: FloatArray
    velocity_north_km_s: FloatArray
    velocity_east_km_s: FloatArray

    @property
    def speed_km_s(self) -> FloatArray:
        """Ground speed."""
        out: FloatArray = np.hypot(self.velocity_north_km_s, self.velocity_east_km_s)
        return out

    @property
    def heading_rad(self) -> FloatArray:
        """Heading, clockwise from north."""
        out: FloatArray = np.arctan2(self.velocity_east_km_s, self.velocity_north_km_s)
        return out

    def to_json(self) -> dict[str, list[float]]:
        """Return the ``samples`` object of the plan JSON."""
        return {
            "t_s": self.t_s.tolist(),
            "north_km": self.north_km.tolist(),
            "east_km": self.east_km.tolist(),
            "speed_km_s": self.speed_km_s.tolist(),
            "heading_rad": self.heading_rad.tolist(),
        }

    @classmethod
    def from_json(cls, document: dict[str, list[float]]) -> TrackSamples:
        """Read the ``samples`` object of the plan JSON back (velocity from speed and heading)."""
        speed = np.asarray(document["speed_km_s"], dtype=float)
        heading = np.asarray(document["heading_rad"], dtype=float)
        return cls(
            np.asarray(document["t_s"], dtype=float),
            np.asarray(document["north_km"], dtype=float),
            np.asarray(document["east_km"], dtype=float),
            speed * np.cos(heading),
            speed * np.sin(heading),
        )

    def within(self, start_s: float = -math.inf, end_s: float = math.inf) -> BoolArray:
        """Return which samples have ``start_s <= t <= end_s`` (to 1e-9 s)."""
        keep: BoolArray = (self.t_s >= start_s - 1e-9) & (self.t_s <= end_s + 1e-9)
        return keep

    def between(self, start_s: float = -math.inf, end_s: float = math.inf) -> TrackSamples:
        """Return the samples with ``start_s <= t <= end_s`` (to 1e-9 s)."""
        keep = self.within(start_s, end_s)
        return TrackSamples(
            self.t_s[keep], self.north_km[keep], self.east_km[keep],
            self.velocity_north_km_s[keep], self.velocity_east_km_s[keep],
        )  # fmt: skip

    def resampled(self, spacing_s: float) -> TrackSamples:
        """Return the samples interpolated onto a grid ``spacing_s`` apart from the first.

        The issue's limits are judged "on the 1 s samples"; a flown track is kept finer (every
        0.5 s), where the L1 law's turn-rate peak at each waypoint shows more sharply.
        """
        grid = np.arange(float(self.t_s[0]), float(self.t_s[-1]) + 1e-9, spacing_s)
        return TrackSamples(
            grid, *(np.interp(grid, self.t_s, getattr(self, k)) for k in (
                "north_km", "east_km", "velocity_north_km_s", "velocity_east_km_s"))
        )  # fmt: skip

    @staticmethod
    def concatenate(parts: list[TrackSamples]) -> TrackSamples:
        """Join legs end to end (a shared endpoint sample is kept once)."""
        return TrackSamples.joined(parts)[0]

    @staticmethod
    def joined(parts: list[TrackSamples]) -> tuple[TrackSamples, list[int]]:
        """Return :meth:`concatenate` of ``parts`` and where each part's first sample is in it.

        A part whose first sample is the previous part's last (the same time) shares it: its
        first sample's index is then the previous part's last one's.
        """
        fields: dict[str, list[FloatArray]] = {k: [] for k in TrackSamples.__dataclass_fields__}
        starts: list[int] = []
        size = 0
        for i, part in enumerate(parts):
            skip = 1 if i and part.t_s.size and parts[i - 1].t_s[-1] == part.t_s[0] else 0
            starts.append(size - skip)
            size += part.t_s.size - skip
            for k in fields:
                fields[k].append(getattr(part, k)[skip:])
        return TrackSamples(**{k: np.concatenate(v) for k, v in fields.items()}), starts


def time_integral(values: FloatArray, t: FloatArray) -> float:
    """Trapezoidal integral of sampled ``values`` over the sample times ``t``."""
    from scipy.integrate import trapezoid  # here: scipy.integrate takes 0.8 s to import

    return float(trapezoid(values, t)) if t.size > 1 else 0.0


def curvature_per_km(samples: TrackSamples) -> FloatArray:
    """Path curvature from the samples alone: heading change per km flown (central differences)."""
    heading = np.unwrap(samples.heading_rad)
    arc = np.concatenate(
        [[0.0], np.cumsum(np.hypot(np.diff(samples.north_km), np.diff(samples.east_km)))]
    )
    # A sample where the aircraft has not moved (a flown track before take-off) is the point
    # before it again: the differences are taken over the samples that advance along the path.
    moved = np.concatenate([[True], np.diff(arc) > 0])
    if int(moved.sum()) < 3:
        return np.zeros(arc.size)
    along: FloatArray = np.abs(np.gradient(heading[moved], arc[moved], edge_order=1))
    out: FloatArray = along[np.cumsum(moved) - 1]
    return out


def resample_polyline(
    points_km: list[tuple[float, float]], speed_km_s: float, t0_s: float = 0.0
) -> TrackSamples:
    """Fly a polyline at constant speed, sampled at 1 s (and at every vertex)."""
    pts = np.asarray(points_km, dtype=float)
    seg = np.diff(pts, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    seg_time = seg_len / speed_km_s
    t_vertex = t0_s + np.concatenate([[0.0], np.cumsum(seg_time)])
    t = np.unique(np.concatenate([np.arange(t0_s, t_vertex[-1], MAX_SAMPLE_SPACING_S), t_vertex]))
    index = np.clip(np.searchsorted(t_vertex, t, side="right") - 1, 0, seg.shape[0] - 1)
    frac = (t - t_vertex[index]) / seg_time[index]
    pos = pts[index] + frac[:, None] * seg[index]
    vel = seg[index] / seg_len[index, None] * speed_km_s
    return TrackSamples(t, pos[:, 0], pos[:, 1], vel[:, 0], vel[:, 1])


def turn_then_straight(
    start_km: tuple[float, float],
    heading_rad: float,
    end_km: tuple[float, float],
    turn_radius_km: float,
    speed_km_s: float,
    t0_s: float = 0.0,
) -> TrackSamples:
    """Fly to a point from a heading the shortest flyable way: a minimum-radius turn, then straight.

    This is what an aircraft flying a leg "straight" does when it does not already point at the
    leg's end (as after the previous leg): it turns toward the end at its minimum radius, to
    whichever side gives the shorter path, then flies the tangent line (the point-reaching case
    of a Dubins path). Flown at constant ``speed_km_s``, sampled at 1 s and at the end.

    Parameters
    ----------
    start_km, end_km
        (north, east) of the leg's ends.
    heading_rad
        Initial heading, clockwise from north.
    turn_radius_km, speed_km_s
        Minimum turn radius and the speed flown.
    t0_s
        Time of the first sample.

    Returns
    -------
    TrackSamples
        The flight; the plain straight line when the end is ahead, or inside both turn circles
        (then no tangent exists and the straight line is the only reference).
    """
    p0, end = np.asarray(start_km, dtype=float), np.asarray(end_km, dtype=float)
    radius = turn_radius_km
    best: tuple[float, float, float] | None = None  # (path length, side, turn angle)
    for side in (1.0, -1.0):  # +1: right (heading increases), -1: left
        centre = p0 + side * radius * np.array([-np.sin(heading_rad), np.cos(heading_rad)])
        if np.hypot(*(end - centre)) <= radius:
            continue  # the end is inside this turn circle: no tangent from it
        angle = _turn_angle_to_face(p0, heading_rad, end, radius, side)
        position = _on_turn(p0, heading_rad, radius, side, angle)
        length = radius * angle + float(np.hypot(*(end - position)))
        if best is None or length < best[0]:
            best = (length, side, angle)
    if best is None or best[2] == 0.0:
        return resample_polyline([start_km, end_km], speed_km_s, t0_s)
    length, side, angle = best
    duration = length / speed_km_s
    t = np.unique(np.concatenate([np.arange(0.0, duration, MAX_SAMPLE_SPACING_S), [duration]]))
    turn_s = radius * angle / speed_km_s
    in_turn = t < turn_s
    phi = np.where(in_turn, t * speed_km_s / radius, angle)
    heading = heading_rad + side * phi
    pos = _on_turn(p0, heading_rad, radius, side, phi).T
    exit_point = _on_turn(p0, heading_rad, radius, side, angle)
    direction = (end - exit_point) / np.hypot(*(end - exit_point))
    pos[~in_turn] = exit_point + (t[~in_turn] - turn_s)[:, None] * speed_km_s * direction
    vel = np.where(
        in_turn[:, None],
        speed_km_s * np.column_stack([np.cos(heading), np.sin(heading)]),
        speed_km_s * direction,
    )
    return TrackSamples(t0_s + t, pos[:, 0], pos[:, 1], vel[:, 0], vel[:, 1])


def _on_turn(p0: FloatArray, heading_rad: float, radius: float, side: float, angle: Any) -> Any:
    """Position after turning ``angle`` (rad; an array gives one column per angle)."""
    centre = p0 + side * radius * np.array([-np.sin(heading_rad), np.cos(heading_rad)])
    psi = heading_rad + side * np.asarray(angle)
    offset = side * radius * np.array([np.sin(psi), -np.cos(psi)])
    return centre.reshape((2,) + (1,) * psi.ndim) + offset


def _turn_angle_to_face(
    p0: FloatArray, heading_rad: float, end: FloatArray, radius: float, side: float
) -> float:
    """Smallest turn angle in [0, 2 pi) after which the heading points at ``end``."""

    def misalignment(angle: float) -> float:
        psi = heading_rad + side * angle
        to_end = end - _on_turn(p0, heading_rad, radius, side, angle)
        return float(np.cos(psi) * to_end[1] - np.sin(psi) * to_end[0])  # cross(heading, to_end)

    def facing(angle: float) -> bool:
        psi = heading_rad + side * angle
        to_end = end - _on_turn(p0, heading_rad, radius, side, angle)
        return float(np.cos(psi) * to_end[0] + np.sin(psi) * to_end[1]) > 0

    if abs(misalignment(0.0)) <= 1e-9 * max(float(np.hypot(*(end - p0))), 1.0) and facing(0.0):
        return 0.0
    grid = np.linspace(0.0, 2 * np.pi, 721)
    # The grid in one array operation (721 Python calls took 0.18 s of a fig9 plan).
    psi = heading_rad + side * grid
    to_end = end[:, None] - _on_turn(p0, heading_rad, radius, side, grid)
    values = (np.cos(psi) * to_end[1] - np.sin(psi) * to_end[0]).tolist()
    for a, b, fa, fb in zip(grid[:-1], grid[1:], values[:-1], values[1:], strict=True):
        if fa == 0.0 and facing(a):
            return float(a)
        if fa * fb < 0:
            root = float(brentq(misalignment, a, b, xtol=1e-12))
            if facing(root):
                return root
    raise ValueError(f"end_km: {tuple(end)} cannot be faced from the turn circle")  # unreachable
