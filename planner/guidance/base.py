"""The interface every guidance model (table, neural network, B-spline) offers the planner."""

from __future__ import annotations

from abc import ABC, abstractmethod
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from planner.arrays import FloatArray

#: Signatures are clamped to this range before PD is looked up (the reference-evaluator rule).
SIGNATURE_MIN = 1e-6
SIGNATURE_MAX = 1.0


class GuidanceModel(ABC):
    """Signature s(elevation, azimuth) and probability of detection PD(s, range).

    Subclasses implement the CasADi expressions once in :meth:`_signature_expr` and
    :meth:`_pd_expr` (on scalar symbols); the numpy methods evaluate either their own vectorised
    code or, by default, the same CasADi functions.

    Attributes
    ----------
    name
        Registry name (``load_guidance(name)``).
    description
        One line for reports.
    signature_params, pd_params
        Number of fitted parameters of each approximator (0 for the table).
    monotone_by_construction
        True when 0 <= PD <= 1, PD non-increasing in range and non-decreasing in signature, and s
        symmetric in +-azimuth hold by the model's form rather than by the fit.
    """

    name: str
    description: str
    signature_params: int
    pd_params: int
    monotone_by_construction: bool = False

    # -- numpy -----------------------------------------------------------------------------------
    def signature(self, elevation_rad: ArrayLike, azimuth_rad: ArrayLike) -> FloatArray:
        """Evaluate the signature on numpy arrays (broadcast together).

        Parameters
        ----------
        elevation_rad
            Elevation of the radar seen from the aircraft, rad.
        azimuth_rad
            Azimuth of the radar from the velocity vector, rad (any real value; wrapped).

        Returns
        -------
        numpy.ndarray
            Signature s (unitless), the broadcast shape of the inputs.
        """
        elev, azim = np.broadcast_arrays(
            np.asarray(elevation_rad, dtype=float), np.asarray(azimuth_rad, dtype=float)
        )
        return self._map_numpy(self.signature_function, elev, azim)

    def pd(self, signature: ArrayLike, range_km: ArrayLike) -> FloatArray:
        """Evaluate the probability of detection on numpy arrays (broadcast together).

        Parameters
        ----------
        signature
            Signature s (unitless).
        range_km
            Slant range to the radar, km.

        Returns
        -------
        numpy.ndarray
            PD, the broadcast shape of the inputs. No engagement-zone masking here; see
            :func:`planner.detection.engagement_masked_pd`.
        """
        sig, rng = np.broadcast_arrays(
            np.asarray(signature, dtype=float), np.asarray(range_km, dtype=float)
        )
        return self._map_numpy(self.pd_function, sig, rng)

    @staticmethod
    def _map_numpy(function: ca.Function, a: FloatArray, b: FloatArray) -> FloatArray:
        if a.size == 0:
            return np.zeros(a.shape)
        out = function(a.reshape(1, -1), b.reshape(1, -1))
        return np.asarray(out, dtype=float).reshape(a.shape)

    # -- CasADi ----------------------------------------------------------------------------------
    def signature_casadi(self, elevation_rad: Any, azimuth_rad: Any) -> Any:
        """CasADi expression of the signature (SX or MX inputs; row vectors map elementwise)."""
        return self.signature_function(elevation_rad, azimuth_rad)

    def pd_casadi(self, signature: Any, range_km: Any) -> Any:
        """CasADi expression of PD (SX or MX inputs; row vectors map elementwise)."""
        return self.pd_function(signature, range_km)

    @cached_property
    def signature_function(self) -> ca.Function:
        """Scalar ``casadi.Function`` (elevation_rad, azimuth_rad) -> signature."""
        return self._scalar_function(
            "signature", ("elevation_rad", "azimuth_rad"), self._signature_expr
        )

    @cached_property
    def pd_function(self) -> ca.Function:
        """Scalar ``casadi.Function`` (signature, range_km) -> PD."""
        return self._scalar_function("pd", ("signature", "range_km"), self._pd_expr)

    def _scalar_function(self, what: str, names: tuple[str, str], build: Any) -> ca.Function:
        sym = ca.MX.sym if self.needs_mx else ca.SX.sym
        a: Any = sym(names[0])
        b: Any = sym(names[1])
        return ca.Function(f"{self.name}_{what}", [a, b], [build(a, b)], list(names), [what])

    #: True when the expressions use MX-only nodes (casadi's B-spline), so functions are MX.
    needs_mx: bool = False

    @abstractmethod
    def _signature_expr(self, elevation_rad: Any, azimuth_rad: Any) -> Any:
        """Build the signature expression on scalar CasADi symbols."""

    @abstractmethod
    def _pd_expr(self, signature: Any, range_km: Any) -> Any:
        """Build the PD expression on scalar CasADi symbols."""


def wrap_angle_rad(angle_rad: Any) -> Any:
    """Wrap an angle to (-pi, pi] (numpy or CasADi)."""
    if isinstance(angle_rad, ca.SX | ca.MX | ca.DM):
        symbol: Any = angle_rad
        return ca.atan2(ca.sin(symbol), ca.cos(symbol))
    return np.arctan2(np.sin(angle_rad), np.cos(angle_rad))


def clamp_signature(signature: Any) -> Any:
    """Clamp a signature to [SIGNATURE_MIN, SIGNATURE_MAX] (numpy or CasADi)."""
    if isinstance(signature, ca.SX | ca.MX | ca.DM):
        return ca.fmin(ca.fmax(signature, SIGNATURE_MIN), SIGNATURE_MAX)
    return np.clip(signature, SIGNATURE_MIN, SIGNATURE_MAX)
