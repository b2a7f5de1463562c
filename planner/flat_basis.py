"""B-spline bases of the flat outputs n(tau), e(tau) on [0, 1] (NTG's internal approximator)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.interpolate import BSpline

from planner.arrays import FloatArray


def ntg_knots(intervals: int, order: int, smoothness: int) -> FloatArray:
    """Return the knot vector on [0, 1] of an NTG flat output.

    ``intervals`` equal pieces, order ``order``, ``smoothness`` continuous derivatives (counting
    the value) at each breakpoint, so interior knots repeat ``order - smoothness`` times and there
    are ``p = l (k - m) + m`` coefficients (Eq. 6).
    """
    if not 0 < smoothness < order:
        raise ValueError(
            f"smoothness: got {smoothness}, expected 1 <= smoothness < order = {order}"
        )
    interior = np.repeat(np.linspace(0.0, 1.0, intervals + 1)[1:-1], order - smoothness)
    return np.concatenate([np.zeros(order), interior, np.ones(order)])


@dataclass(frozen=True)
class FlatBasis:
    """Basis functions of one flat output and their derivatives at given points.

    Attributes
    ----------
    knots
        Full knot vector.
    order
        Spline order k (degree k - 1).
    """

    knots: FloatArray
    order: int

    @classmethod
    def ntg(cls, intervals: int, order: int, smoothness: int) -> FlatBasis:
        """Build the basis with these pieces, order and smoothness (see :func:`ntg_knots`)."""
        return cls(ntg_knots(intervals, order, smoothness), order)

    @property
    def n_coefficients(self) -> int:
        """Number of coefficients p."""
        return int(self.knots.size - self.order)

    @cached_property
    def _identity_spline(self) -> BSpline:
        return BSpline(self.knots, np.eye(self.n_coefficients), self.order - 1)

    def matrix(self, tau: FloatArray, derivative: int = 0) -> FloatArray:
        """``M[j, i]`` = i-th basis function's ``derivative``-th derivative at ``tau[j]``."""
        spline = (
            self._identity_spline
            if derivative == 0
            else self._identity_spline.derivative(derivative)
        )
        out: FloatArray = np.asarray(spline(np.clip(tau, 0.0, 1.0)), dtype=float)
        return out

    def greville(self) -> FloatArray:
        """Greville abscissae: coefficients set to f(greville) reproduce any linear f exactly."""
        k = self.order
        return np.array([self.knots[i + 1 : i + k].mean() for i in range(self.n_coefficients)])

    def fit(self, tau: FloatArray, values: FloatArray) -> FloatArray:
        """Least-squares coefficients of the spline closest to ``values`` at ``tau``."""
        coef, *_ = np.linalg.lstsq(self.matrix(tau), values, rcond=None)
        return np.asarray(coef, dtype=np.float64)

    def evaluate(
        self, coefficients: FloatArray, tau: FloatArray, derivative: int = 0
    ) -> FloatArray:
        """Value (or derivative with respect to tau) of the spline with ``coefficients``."""
        spline = BSpline(self.knots, coefficients, self.order - 1)
        if derivative:
            spline = spline.derivative(derivative)
        out: FloatArray = np.asarray(spline(np.clip(tau, 0.0, 1.0)), dtype=float)
        return out
