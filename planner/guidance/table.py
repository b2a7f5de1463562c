"""The reference guidance model: the tables themselves, interpolated by the evaluator's rule.

Signature: fold azimuth to |alpha| in [0, 180] deg, interpolate log10 s bilinearly in
(|alpha| deg, elevation deg) on the Table 1 grid. PD: clamp s to [1e-6, 1]; for each PD column find
its range r_c(s) by interpolating that column of Table 2 linearly in log10 s; PD is 0.99 up to
r_0.99, linear in r between consecutive columns and 0 beyond r_0.01.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.arrays import FloatArray
from planner.guidance.base import GuidanceModel, clamp_signature, wrap_angle_rad
from planner.tables import load_detection_table, load_signature_table


def _bracket(grid: FloatArray, x: FloatArray) -> tuple[NDArray[np.intp], FloatArray]:
    """Interval index and weight of ``x`` on an ascending grid (clamped to the grid's span).

    The weight is 0 at the left node and 1 at the right one, so ``(1 - w) a + w b`` returns table
    values exactly at the nodes.
    """
    x = np.clip(x, grid[0], grid[-1])
    index = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, grid.size - 2)
    weight = (x - grid[index]) / (grid[index + 1] - grid[index])
    return index, weight


class TableGuidance(GuidanceModel):
    """Tables 1 and 2 interpolated by the reference-evaluator rule (docs/facts.md).

    This is the model every plan is scored with. Its numpy methods are exact at every table entry;
    its CasADi counterparts are piecewise-linear (casadi ``interpolant`` and ``if_else``) and agree
    with numpy, but are not smooth enough for the optimiser.
    """

    name = "table"
    description = "Tables 1-2 interpolated (reference evaluator)"
    signature_params = 0
    pd_params = 0
    monotone_by_construction = True

    def __init__(self) -> None:
        self.signature_table = load_signature_table()
        self.detection_table = load_detection_table()
        self._log_signature = np.log10(self.signature_table.signature)
        self._log_rows = np.log10(self.detection_table.signature)
        # PD columns in order of increasing range (0.99 ... 0.01).
        self._pd_columns = self.detection_table.pd
        self._range_columns = self.detection_table.range_km

    # -- numpy -----------------------------------------------------------------------------------
    def signature(self, elevation_rad: ArrayLike, azimuth_rad: ArrayLike) -> FloatArray:
        """Bilinear interpolation of log10 s in (|azimuth| deg, elevation deg); see module doc."""
        elev_deg, azim_rad = np.broadcast_arrays(
            np.degrees(np.asarray(elevation_rad, dtype=float)), np.asarray(azimuth_rad, dtype=float)
        )
        abs_azim_deg = np.abs(np.degrees(wrap_angle_rad(azim_rad)))
        table = self.signature_table
        i, wi = _bracket(table.elevation_deg, elev_deg)
        j, wj = _bracket(table.abs_azimuth_deg, abs_azim_deg)
        s = table.signature
        # Bilinear in log10 s, written as a weighted geometric mean so that at a node (weights
        # exactly 0 and 1) the printed entry comes back bit-exactly.
        out: FloatArray = (
            s[i, j] ** ((1 - wi) * (1 - wj))
            * s[i, j + 1] ** ((1 - wi) * wj)
            * s[i + 1, j] ** (wi * (1 - wj))
            * s[i + 1, j + 1] ** (wi * wj)
        )
        return out

    def column_ranges_km(self, signature: ArrayLike) -> FloatArray:
        """Range of each PD column for the given signatures, shape ``(..., 4)``.

        Each column of Table 2 is interpolated linearly in log10 s between its rows.
        """
        log_s = np.log10(clamp_signature(np.asarray(signature, dtype=float)))
        i, w = _bracket(self._log_rows, log_s)
        r = self._range_columns
        return (1 - w)[..., None] * r[i] + w[..., None] * r[i + 1]

    def pd(self, signature: ArrayLike, range_km: ArrayLike) -> FloatArray:
        """PD by the reference rule: 0.99 to r_0.99, linear in r between columns, 0 past r_0.01."""
        sig, rng = np.broadcast_arrays(
            np.asarray(signature, dtype=float), np.asarray(range_km, dtype=float)
        )
        columns = self.column_ranges_km(sig)  # (..., 4), ascending in range
        pd_cols = self._pd_columns
        # Number of column ranges strictly below r: 0 -> inside r_0.99, 4 -> beyond r_0.01.
        k = np.sum(columns < rng[..., None], axis=-1)
        inner = np.clip(k - 1, 0, pd_cols.size - 2)
        r_lo = np.take_along_axis(columns, inner[..., None], axis=-1)[..., 0]
        r_hi = np.take_along_axis(columns, (inner + 1)[..., None], axis=-1)[..., 0]
        w = np.clip((rng - r_lo) / (r_hi - r_lo), 0.0, 1.0)
        between = (1 - w) * pd_cols[inner] + w * pd_cols[inner + 1]
        out: FloatArray = np.where(k == 0, pd_cols[0], np.where(k >= pd_cols.size, 0.0, between))
        return out

    # -- CasADi ----------------------------------------------------------------------------------
    def _signature_expr(self, elevation_rad: Any, azimuth_rad: Any) -> Any:
        table = self.signature_table
        log_interp = ca.interpolant(
            "table_log_signature",
            "linear",
            [list(table.elevation_deg), list(table.abs_azimuth_deg)],
            self._log_signature.ravel(order="F").tolist(),
        )
        elev_deg = ca.fmin(ca.fmax(elevation_rad * 180 / np.pi, -90.0), 90.0)
        abs_azim_deg = ca.fabs(wrap_angle_rad(azimuth_rad)) * 180 / np.pi
        return 10 ** log_interp(ca.vertcat(elev_deg, abs_azim_deg))

    def _pd_expr(self, signature: Any, range_km: Any) -> Any:
        column_interp = ca.interpolant(
            "table_column_ranges",
            "linear",
            [list(self._log_rows)],
            self._range_columns.ravel().tolist(),  # row-major: value dimension fastest
        )
        log_s = ca.log10(clamp_signature(signature))
        log_s = ca.fmin(ca.fmax(log_s, self._log_rows[0]), self._log_rows[-1])
        columns = column_interp(log_s)
        pd_cols = self._pd_columns
        expr: Any = ca.DM(0.0)
        # Build from the far end inward: beyond r_0.01 -> 0, then each linear piece, then 0.99.
        for c in range(pd_cols.size - 2, -1, -1):
            r_lo, r_hi = columns[c], columns[c + 1]
            piece = pd_cols[c] + (pd_cols[c + 1] - pd_cols[c]) * (range_km - r_lo) / (r_hi - r_lo)
            expr = ca.if_else(range_km <= r_hi, piece, expr)
        return ca.if_else(range_km <= columns[0], pd_cols[0], expr)
