"""A planned leg as a function of time: the flat outputs' B-splines, evaluated anywhere.

Like python-control's ``flatsys`` (``point_to_point`` returns a ``SystemTrajectory`` with an
``eval(t)``), a solved leg is not only its 1 s samples: :class:`LegTrajectory` holds the
B-spline coefficients of the flat outputs n(tau), e(tau), tau = (t - t0) / T (Eqs. 8-9), and
gives position, velocity, speed, heading and curvature at any time of the leg, vectorised.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import BSpline, make_interp_spline

from planner.arrays import FloatArray
from planner.track import MAX_SAMPLE_SPACING_S, TrackSamples


@dataclass(frozen=True)
class TrajectoryState(TrackSamples):
    """The kinematic state along a leg at the times asked for, with the path's curvature."""

    #: Signed path curvature (1/km), positive turning right (heading increasing).
    curvature_per_km: FloatArray


@dataclass(frozen=True, eq=False)
class LegTrajectory:
    """One leg's flat outputs as B-splines in tau = (t - start_time_s) / final_time_s.

    Parameters
    ----------
    knots
        Knot vector on [0, 1].
    order
        Spline order k (degree k - 1).
    coefficients
        ``(p, 2)`` array: north and east coefficients (km), p = len(knots) - order.
    final_time_s
        Duration T of the leg.
    start_time_s
        Mission time of the leg's first point.
    """

    knots: FloatArray
    order: int
    coefficients: FloatArray
    final_time_s: float
    start_time_s: float = 0.0
    _spline: BSpline = field(init=False, repr=False)

    def __post_init__(self) -> None:
        knots = np.asarray(self.knots, dtype=float)
        coefficients = np.asarray(self.coefficients, dtype=float)
        if coefficients.shape != (knots.size - self.order, 2):
            raise ValueError(
                f"coefficients: got shape {coefficients.shape}, expected "
                f"({knots.size - self.order}, 2) for {knots.size} knots of order {self.order}"
            )
        if not self.final_time_s > 0:
            raise ValueError(f"final_time_s: got {self.final_time_s!r}, expected a duration > 0")
        object.__setattr__(self, "knots", knots)
        object.__setattr__(self, "coefficients", coefficients)
        object.__setattr__(self, "_spline", BSpline(knots, coefficients, self.order - 1))

    @classmethod
    def through_samples(cls, samples: TrackSamples) -> LegTrajectory:
        """Return the cubic spline through a sampled flight's positions.

        For a leg with no spline of its own.

        Used for legs flown as their turn-then-straight flight and for plan files written before
        trajectories were stored: at 1 s spacing the interpolant stays within millimetres of a
        turn of the aircraft's radius.
        """
        t = samples.t_s
        duration = float(t[-1] - t[0])
        tau = (t - t[0]) / duration
        points = np.column_stack([samples.north_km, samples.east_km])
        spline = make_interp_spline(tau, points, k=min(3, t.size - 1))
        return cls(spline.t, spline.k + 1, spline.c, duration, float(t[0]))

    @property
    def end_time_s(self) -> float:
        """Mission time of the leg's last point."""
        return self.start_time_s + self.final_time_s

    @cached_property
    def _derivatives(self) -> tuple[BSpline, BSpline]:
        return self._spline.derivative(1), self._spline.derivative(2)

    def _tau(self, t_s: ArrayLike) -> FloatArray:
        t = np.asarray(t_s, dtype=float)
        slack = 1e-9 * max(1.0, abs(self.end_time_s))
        if t.size and (t.min() < self.start_time_s - slack or t.max() > self.end_time_s + slack):
            raise ValueError(
                f"t_s: got times in [{t.min():.6g}, {t.max():.6g}] s, expected times within the "
                f"leg [{self.start_time_s:.6g}, {self.end_time_s:.6g}] s"
            )
        out: FloatArray = np.clip((t - self.start_time_s) / self.final_time_s, 0.0, 1.0)
        return out

    def eval(self, t_s: ArrayLike) -> TrajectoryState:
        """Return the state at mission times ``t_s`` (any shape; all within the leg).

        Raises
        ------
        ValueError
            For a time outside [start_time_s, start_time_s + final_time_s].
        """
        return self._state(self._tau(t_s), np.asarray(t_s, dtype=float))

    def _state(self, tau: FloatArray, t_s: FloatArray) -> TrajectoryState:
        first, second = self._derivatives
        position = self._spline(tau)
        d1 = first(tau) / self.final_time_s  # km/s
        d2 = second(tau) / self.final_time_s**2
        cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        speed = np.hypot(d1[..., 0], d1[..., 1])
        curvature = np.divide(cross, speed**3, out=np.zeros_like(cross), where=speed > 0)
        return TrajectoryState(
            t_s,
            position[..., 0],
            position[..., 1],
            d1[..., 0],
            d1[..., 1],
            curvature,
        )

    def position_km(self, t_s: ArrayLike) -> FloatArray:
        """(north, east) at ``t_s``, stacked on the last axis."""
        out: FloatArray = self._spline(self._tau(t_s))
        return out

    def sample(self, spacing_s: float = MAX_SAMPLE_SPACING_S) -> TrackSamples:
        """Return samples every ``spacing_s`` from the leg's start, and at its end."""
        local = np.unique(
            np.concatenate([np.arange(0.0, self.final_time_s, spacing_s), [self.final_time_s]])
        )
        # tau from the leg's own clock: the last sample is exactly tau = 1.
        state = self._state(local / self.final_time_s, self.start_time_s + local)
        t = state.t_s
        return TrackSamples(
            t, state.north_km, state.east_km, state.velocity_north_km_s, state.velocity_east_km_s
        )
