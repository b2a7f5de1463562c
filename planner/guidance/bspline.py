"""Tensor-product B-spline guidance models (Sec. IV.C), fitted by least squares with scipy.

Orders and sizes are the paper's: order 4 (cubic) with 9 coefficients and order 2 (linear) with 11
for the signature (99), order 2 with 7 and order 4 with 30 for PD (210).

Which axis gets which order follows from the data (see the issue note): with knots at the data
sites, a cubic on the 7 elevation rows has 7 + 2 = 9 coefficients and a linear spline on the 11
signed azimuth columns has 11; a linear spline on the 7 signature rows has 7 and a cubic on the 28
distinct ranges of Table 2 has 28 + 2 = 30. The paper's PD pairing (k_s = 2, p = 7; k_r = 4,
q = 30) matches this exactly; its signature labels (k_alpha = 4 with g = 9) do not fit the 11
azimuth columns, so the model ``bspline`` follows the data (cubic in elevation, linear in azimuth)
and ``bspline_literal`` keeps the printed labels (cubic in azimuth with 9, linear in elevation with
11), both fitted and scored the same way.

The fit targets are raw s and raw PD, as in the paper; the samples are the reference evaluator's
surface (which passes through every table entry) on a dense grid along the cubic axis, so the
least-squares problem is well posed (Schoenberg-Whitney) and the spline sees what plans are scored
on.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
from scipy.interpolate import BSpline, make_interp_spline, make_lsq_spline

from planner.arrays import FloatArray
from planner.guidance.base import GuidanceModel, clamp_signature, wrap_angle_rad
from planner.guidance.table import TableGuidance
from planner.tables import load_detection_table, load_signature_table


def clamped_knots(breakpoints: FloatArray, order: int) -> FloatArray:
    """Knot vector with the end breakpoints repeated ``order`` times (simple interior knots)."""
    bp = np.asarray(breakpoints, dtype=float)
    return np.concatenate([np.repeat(bp[0], order - 1), bp, np.repeat(bp[-1], order - 1)])


@dataclass(frozen=True)
class TensorBSpline:
    """A bivariate tensor-product B-spline ``f(x0, x1) = sum_ij B_i(x0) B_j(x1) c_ij``.

    Attributes
    ----------
    knots
        Full knot vector of each axis.
    orders
        Order (degree + 1) of each axis.
    coefficients
        Shape ``(n0, n1)`` with ``n_d = len(knots[d]) - orders[d]``.
    """

    knots: tuple[FloatArray, FloatArray]
    orders: tuple[int, int]
    coefficients: FloatArray

    @property
    def n_params(self) -> int:
        """Number of coefficients."""
        return int(self.coefficients.size)

    def domain(self, axis: int) -> tuple[float, float]:
        """Span of the knots of ``axis``; inputs are clamped to it."""
        return float(self.knots[axis][0]), float(self.knots[axis][-1])

    def _clamp(self, axis: int, x: Any) -> Any:
        lo, hi = self.domain(axis)
        if isinstance(x, ca.SX | ca.MX | ca.DM):
            return ca.fmin(ca.fmax(x, lo), hi)
        return np.clip(x, lo, hi)

    def __call__(self, x0: Any, x1: Any) -> Any:
        """Evaluate on numpy arrays (broadcast) or on scalar CasADi MX expressions."""
        x0, x1 = self._clamp(0, x0), self._clamp(1, x1)
        if isinstance(x0, ca.SX | ca.MX) or isinstance(x1, ca.SX | ca.MX):
            return self.casadi_function(ca.vertcat(x0, x1))
        a, b = np.broadcast_arrays(np.asarray(x0, dtype=float), np.asarray(x1, dtype=float))
        basis0 = BSpline.design_matrix(a.ravel(), self.knots[0], self.orders[0] - 1)
        basis1 = BSpline.design_matrix(b.ravel(), self.knots[1], self.orders[1] - 1)
        values = np.sum(np.asarray(basis0 @ self.coefficients) * basis1.toarray(), axis=1)
        return values.reshape(a.shape)

    @cached_property
    def casadi_function(self) -> ca.Function:
        """``casadi.Function.bspline`` with these knots and coefficients (MX, exact derivatives)."""
        return ca.Function.bspline(
            "tensor_bspline",
            [list(self.knots[0]), list(self.knots[1])],
            self.coefficients.ravel(order="F").tolist(),  # first axis fastest
            [self.orders[0] - 1, self.orders[1] - 1],
            1,
            {},
        )


#: Least-squares weight of a table entry relative to a sample of the reference surface between
#: entries: the spline passes (nearly) through the table, and the dense samples fix what the table
#: leaves free.
TABLE_SITE_WEIGHT = 1e3


def _lsq_axis(
    x: FloatArray, y: FloatArray, t: FloatArray, order: int, weight: FloatArray, axis: int
) -> FloatArray:
    """One axis of a tensor fit: interpolation when sites equal coefficients, else weighted LSQ."""
    k = order - 1
    if x.size == len(t) - order and k == 1:
        spline = make_interp_spline(x, y, k=k, t=t, axis=axis)
    else:
        spline = make_lsq_spline(x, y, t, k=k, w=weight, axis=axis)
    return np.moveaxis(np.asarray(spline.c, dtype=float), 0, axis)  # BSpline keeps its axis first


def fit_tensor_bspline(
    x0: FloatArray,
    x1: FloatArray,
    values: FloatArray,
    knots: tuple[FloatArray, FloatArray],
    orders: tuple[int, int],
    weights: tuple[FloatArray, FloatArray] | None = None,
) -> TensorBSpline:
    """Weighted least-squares fit of a tensor-product B-spline to gridded data.

    With separable weights ``w0[i] * w1[j]`` the full least-squares problem on a grid separates into
    one 1-D weighted fit per axis (the weighted pseudo-inverse of a Kronecker product is the
    Kronecker product of the pseudo-inverses), each done by
    :func:`scipy.interpolate.make_lsq_spline`; an axis whose sites equal its (linear)
    coefficients is interpolated by :func:`scipy.interpolate.make_interp_spline`.

    Parameters
    ----------
    x0, x1
        Ascending sample sites of each axis.
    values
        ``values[i, j]`` at ``(x0[i], x1[j])``.
    knots, orders
        Knot vectors and orders of the two axes.
    weights
        Per-site weights of each axis (default all ones).

    Returns
    -------
    TensorBSpline
    """
    w = weights if weights is not None else (np.ones(x0.size), np.ones(x1.size))
    coef = _lsq_axis(x0, np.asarray(values, dtype=float), knots[0], orders[0], w[0], axis=0)
    coef = _lsq_axis(x1, coef, knots[1], orders[1], w[1], axis=1)
    return TensorBSpline((knots[0], knots[1]), orders, coef)


def table_site_weights(sites: FloatArray, table_sites: FloatArray) -> FloatArray:
    """Weight :data:`TABLE_SITE_WEIGHT` at sites that are table entries, 1 elsewhere."""
    on_table = np.isin(np.round(sites, 9), np.round(table_sites, 9))
    return np.where(on_table, TABLE_SITE_WEIGHT, 1.0)


@dataclass(frozen=True)
class SplineAxes:
    """Which order each guidance axis gets (the two readings of the paper's labels)."""

    elevation_order: int
    azimuth_order: int


class BSplineGuidance(GuidanceModel):
    """Tensor-product B-spline signature s(azim, elev) and PD(s, r), paper orders and sizes."""

    name = "bspline"
    description = "paper B-splines: s cubic(elev) x linear(azim) 9x11, PD linear(s) x cubic(r) 7x30"
    needs_mx = True
    axes = SplineAxes(elevation_order=4, azimuth_order=2)

    def __init__(self) -> None:
        self.signature_spline = self._fit_signature()
        self.pd_spline = self._fit_pd()
        self.signature_params = self.signature_spline.n_params
        self.pd_params = self.pd_spline.n_params

    def _fit_signature(self) -> TensorBSpline:
        table, reference = load_signature_table(), TableGuidance()
        signed_azim = np.concatenate([-table.abs_azimuth_deg[:0:-1], table.abs_azimuth_deg])
        if self.axes.elevation_order == 4:
            elev_knots = clamped_knots(table.elevation_deg, 4)  # 9 coefficients
            azim_knots = clamped_knots(signed_azim, 2)  # 11 coefficients
            elev_sites = np.arange(-90.0, 90.0 + 1e-9, 0.5)
            azim_sites = signed_azim
        else:
            # Printed labels: cubic in azimuth with 9 coefficients (5 interior knots, placed at the
            # jumps and nose-on), linear in elevation with 11 (breakpoints at the rows and between
            # the widest gaps).
            azim_knots = clamped_knots(
                np.array([-180.0, -159.5, -30.5, 0.0, 30.5, 159.5, 180.0]), 4
            )
            elev_knots = clamped_knots(
                np.array([-90.0, -67.5, -45.0, -20.0, -10.0, 0.0, 10.0, 20.0, 45.0, 67.5, 90.0]), 2
            )
            elev_sites = np.arange(-90.0, 90.0 + 1e-9, 0.5)
            azim_sites = np.arange(-180.0, 180.0 + 1e-9, 0.25)
        elev_grid, azim_grid = np.meshgrid(
            np.radians(elev_sites), np.radians(azim_sites), indexing="ij"
        )
        values = reference.signature(elev_grid, azim_grid)
        weights = (
            table_site_weights(elev_sites, table.elevation_deg),
            table_site_weights(azim_sites, signed_azim),
        )
        orders = (self.axes.elevation_order, self.axes.azimuth_order)
        return fit_tensor_bspline(
            elev_sites, azim_sites, values, (elev_knots, azim_knots), orders, weights
        )

    def _fit_pd(self) -> TensorBSpline:
        """Cubic-in-range fit per signature row, then linear in s through the rows.

        The s axis interpolates at its 7 knots (its design matrix is the identity), so the tensor
        least-squares problem separates into one range fit per row, each with its own 4 table
        entries weighted in.
        """
        table, reference = load_detection_table(), TableGuidance()
        range_breaks = np.unique(table.range_km.ravel())  # 28 distinct ranges -> 30 cubic coefs
        range_knots = clamped_knots(range_breaks, 4)
        dense = np.linspace(range_breaks[0], range_breaks[-1], 1500)
        rows = []
        for sig, table_ranges in zip(table.signature, table.range_km, strict=True):
            sites = np.unique(np.concatenate([dense, table_ranges]))
            values = reference.pd(np.full(sites.shape, sig), sites)
            weight = table_site_weights(sites, table_ranges)
            rows.append(make_lsq_spline(sites, values, range_knots, k=3, w=weight).c)
        knots = (clamped_knots(table.signature, 2), range_knots)
        return TensorBSpline(knots, (2, 4), np.array(rows, dtype=float))

    # The spline's first axis is elevation (deg), its second signed azimuth (deg).
    def signature(self, elevation_rad: Any, azimuth_rad: Any) -> FloatArray:
        """Spline value s (raw; may leave [1e-6, 1] between samples)."""
        out: FloatArray = self.signature_spline(
            np.degrees(elevation_rad),
            np.degrees(wrap_angle_rad(np.asarray(azimuth_rad, dtype=float))),
        )
        return out

    def pd(self, signature: Any, range_km: Any) -> FloatArray:
        """Spline value PD (raw; may overshoot [0, 1])."""
        out: FloatArray = self.pd_spline(
            clamp_signature(np.asarray(signature, dtype=float)), range_km
        )
        return out

    def _signature_expr(self, elevation_rad: Any, azimuth_rad: Any) -> Any:
        return self.signature_spline(
            elevation_rad * (180 / np.pi), wrap_angle_rad(azimuth_rad) * (180 / np.pi)
        )

    def _pd_expr(self, signature: Any, range_km: Any) -> Any:
        return self.pd_spline(clamp_signature(signature), range_km)


class LiteralBSplineGuidance(BSplineGuidance):
    """``bspline`` with the paper's printed axis labels: cubic in azimuth, linear in elevation."""

    name = "bspline_literal"
    description = (
        "paper B-splines, printed labels: s cubic(azim) 9 x linear(elev) 11, PD as bspline"
    )
    axes = SplineAxes(elevation_order=2, azimuth_order=4)
