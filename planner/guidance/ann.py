"""Neural-network guidance models, evaluated in numpy and CasADi from shipped weights.

Three models share one weights file (``planner/data/ann_weights.json``, written by
``lowobs guidance fit``):

``ann``
    The paper's networks (Sec. IV.B, Eq. 19): s(elevation, azimuth) by a 2-7-5-1 tanh network and
    PD(s, r) by a 2-5-3-1 tanh network, on raw inputs (rad, unitless s, km) and raw outputs.
``ann_log``
    The same architectures on better-posed features: (elevation, cos azimuth) -> log10 s, which is
    even in azimuth and continuous through +-180 deg; and (log10 s, r) -> PD.
``ann_physics``
    ``ann_log``'s signature network, and PD as a monotone function of rho = r s^(-1/4) alone
    (docs/facts.md: Table 2): PD = 0.99 sum_j c_j sigmoid(a_j (b_j - ln rho)) with
    c_j > 0, sum c_j = 1 and a_j > 0, so 0 <= PD <= 0.99, PD falls with range and rises with
    signature by construction.

Input and output normalisation are folded into the first and last layers, so each network is
exactly the paper's parameter count: 2-7-5-1 has 67 weights and biases, 2-5-3-1 has 37
(docs/facts.md).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from planner.arrays import FloatArray
from planner.detection import PD_CAP
from planner.guidance.base import GuidanceModel, clamp_signature, wrap_angle_rad
from planner.symbolic import is_symbolic, ops_for

WEIGHTS_FILE = "ann_weights.json"
MIN_RANGE_KM = 1e-3


@dataclass(frozen=True)
class TanhNetwork:
    """Feed-forward network: tanh hidden layers, one linear output unit (Eq. 19).

    Attributes
    ----------
    weights
        ``weights[k]`` has shape (units_out, units_in).
    biases
        ``biases[k]`` has shape (units_out,).
    """

    weights: tuple[FloatArray, ...]
    biases: tuple[FloatArray, ...]

    @property
    def n_params(self) -> int:
        """Number of weights and biases."""
        return int(sum(w.size + b.size for w, b in zip(self.weights, self.biases, strict=True)))

    @property
    def architecture(self) -> str:
        """Layer sizes, e.g. ``"2-7-5-1"``."""
        sizes = [self.weights[0].shape[1], *(w.shape[0] for w in self.weights)]
        return "-".join(str(s) for s in sizes)

    def __call__(self, inputs: Sequence[Any]) -> Any:
        """Evaluate on numpy arrays (broadcast) or on scalar CasADi expressions."""
        if is_symbolic(*inputs):
            h: Any = ca.vertcat(*inputs)
            for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
                h = ca.mtimes(ca.DM(w), h) + ca.DM(b)
                if k < len(self.weights) - 1:
                    h = ca.tanh(h)
            return h
        x = np.stack(np.broadcast_arrays(*[np.asarray(i, dtype=float) for i in inputs]), axis=-1)
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = x @ w.T + b
            if k < len(self.weights) - 1:
                x = np.tanh(x)
        return x[..., 0]

    def to_json(self) -> dict[str, Any]:
        """Return the serialisable form (floats round-trip exactly through ``repr``)."""
        return {
            "kind": "tanh_mlp",
            "architecture": self.architecture,
            "layers": [
                {"weight": w.tolist(), "bias": b.tolist()}
                for w, b in zip(self.weights, self.biases, strict=True)
            ],
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TanhNetwork:
        """Inverse of :meth:`to_json`."""
        layers = data["layers"]
        return cls(
            tuple(np.array(layer["weight"], dtype=float) for layer in layers),
            tuple(np.array(layer["bias"], dtype=float) for layer in layers),
        )


@dataclass(frozen=True)
class MonotoneDetection:
    """PD as a decreasing function of ln(rho), rho = r s^(-1/4): a sum of positive sigmoids.

    ``PD = cap * sum_j c_j * sigmoid(a_j * (b_j - ln rho))`` with sigmoid written through tanh.

    Attributes
    ----------
    weight
        c_j > 0, summing to 1.
    slope
        a_j > 0 (per unit ln rho).
    center
        b_j, ln rho (km) where term j is half on.
    cap
        PD as rho -> 0 (0.99, the table's top column).
    """

    weight: FloatArray
    slope: FloatArray
    center: FloatArray
    cap: float = PD_CAP

    @property
    def n_params(self) -> int:
        """Number of stored parameters (the c_j carry one constraint, sum = 1)."""
        return int(self.weight.size + self.slope.size + self.center.size)

    def __call__(self, log_rho: Any) -> Any:
        """Evaluate on a numpy array or a scalar CasADi expression of ln(rho)."""
        ops = ops_for(log_rho)
        total: Any = 0.0
        for c, a, b in zip(self.weight, self.slope, self.center, strict=True):
            total = total + float(c) * 0.5 * (1.0 + ops.tanh(0.5 * float(a) * (float(b) - log_rho)))
        return self.cap * total

    def to_json(self) -> dict[str, Any]:
        """Return the serialisable form."""
        return {
            "kind": "monotone_sigmoid_sum",
            "weight": self.weight.tolist(),
            "slope": self.slope.tolist(),
            "center": self.center.tolist(),
            "cap": self.cap,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> MonotoneDetection:
        """Inverse of :meth:`to_json`."""
        return cls(
            np.array(data["weight"], dtype=float),
            np.array(data["slope"], dtype=float),
            np.array(data["center"], dtype=float),
            float(data["cap"]),
        )


# -- features (one definition, numpy and CasADi) ------------------------------------------------
def paper_signature_features(elevation_rad: Any, azimuth_rad: Any) -> list[Any]:
    """Return the paper's raw inputs: elevation and azimuth in rad (azimuth wrapped)."""
    return [elevation_rad, wrap_angle_rad(azimuth_rad)]


def log_signature_features(elevation_rad: Any, azimuth_rad: Any) -> list[Any]:
    """Elevation (rad) and cos(azimuth): even in azimuth, continuous through +-180 deg."""
    return [elevation_rad, ops_for(azimuth_rad).cos(azimuth_rad)]


def log10_signature(signature: Any) -> Any:
    """log10 of the clamped signature (numpy or CasADi)."""
    clamped = clamp_signature(signature)
    return ca.log10(clamped) if is_symbolic(clamped) else np.log10(clamped)


def log_rho(signature: Any, range_km: Any) -> Any:
    """ln(rho) with rho = r s^(-1/4), the radar-equation invariant of Table 2 (docs/facts.md)."""
    ops = ops_for(signature, range_km)
    # Ranges below 1 m are clamped: ln(0) would make PD undefined at the radar itself.
    if is_symbolic(range_km):
        range_km = ca.fmax(range_km, MIN_RANGE_KM)
    else:
        range_km = np.maximum(range_km, MIN_RANGE_KM)
    return ops.log(range_km) - 0.25 * ops.log(clamp_signature(signature))


# -- weights file ----------------------------------------------------------------------------------
def default_weights_path() -> Path:
    """Path of the shipped weights inside the package."""
    return Path(str(resources.files("planner").joinpath("data", WEIGHTS_FILE)))


@lru_cache(maxsize=4)
def load_weights(path: str | None = None) -> dict[str, Any]:
    """Read the weights file (default: the shipped one).

    Raises
    ------
    FileNotFoundError
        If the file is missing: run ``lowobs guidance fit``.
    """
    file = Path(path) if path else default_weights_path()
    if not file.exists():
        raise FileNotFoundError(
            f"guidance weights file {file} is missing; run 'lowobs guidance fit' to train it"
        )
    data: dict[str, Any] = json.loads(file.read_text(encoding="utf-8"))
    return data


def _network(weights: dict[str, Any], key: str) -> Any:
    try:
        entry = weights["networks"][key]
    except KeyError as exc:
        raise KeyError(
            f"weights file has no network {key!r}; retrain with 'lowobs guidance fit'"
        ) from exc
    if entry["kind"] == "tanh_mlp":
        return TanhNetwork.from_json(entry)
    return MonotoneDetection.from_json(entry)


# -- models ---------------------------------------------------------------------------------
class PaperAnnGuidance(GuidanceModel):
    """The paper's 2-7-5-1 signature and 2-5-3-1 PD tanh networks on raw inputs (``ann``)."""

    name = "ann"
    description = "paper ANN: (elev, azim)->s 2-7-5-1, (s, r)->PD 2-5-3-1"

    def __init__(self, weights: dict[str, Any] | None = None) -> None:
        weights = weights if weights is not None else load_weights()
        self.signature_net: TanhNetwork = _network(weights, f"{self.name}.signature")
        self.pd_net: TanhNetwork = _network(weights, f"{self.name}.pd")
        self.signature_params = self.signature_net.n_params
        self.pd_params = self.pd_net.n_params

    def signature(self, elevation_rad: Any, azimuth_rad: Any) -> FloatArray:
        """Network output s (may leave [1e-6, 1] between samples)."""
        out: FloatArray = self.signature_net(paper_signature_features(elevation_rad, azimuth_rad))
        return out

    def pd(self, signature: Any, range_km: Any) -> FloatArray:
        """Network output PD (not clipped: the report measures where it leaves [0, 1])."""
        out: FloatArray = self.pd_net([signature, range_km])
        return out

    def _signature_expr(self, elevation_rad: Any, azimuth_rad: Any) -> Any:
        return self.signature_net(paper_signature_features(elevation_rad, azimuth_rad))

    def _pd_expr(self, signature: Any, range_km: Any) -> Any:
        return self.pd_net([signature, range_km])


class _LogSignatureGuidance(GuidanceModel):
    """The 2-7-5-1 network on (elevation, cos azimuth) -> log10 s, shared by two models."""

    def __init__(self, weights: dict[str, Any] | None = None) -> None:
        weights = weights if weights is not None else load_weights()
        self.signature_net: TanhNetwork = _network(weights, "ann_log.signature")
        self.signature_params = self.signature_net.n_params

    def signature(self, elevation_rad: Any, azimuth_rad: Any) -> FloatArray:
        """``10 ** net(elevation, cos azimuth)``; positive and even in azimuth by construction."""
        out: FloatArray = 10.0 ** self.signature_net(
            log_signature_features(elevation_rad, azimuth_rad)
        )
        return out

    def _signature_expr(self, elevation_rad: Any, azimuth_rad: Any) -> Any:
        return 10 ** self.signature_net(log_signature_features(elevation_rad, azimuth_rad))


class LogAnnGuidance(_LogSignatureGuidance):
    """Paper architectures on (elev, cos azim) -> log10 s and (log10 s, r) -> PD (``ann_log``)."""

    name = "ann_log"
    description = "ANN on log scale: (elev, cos azim)->log10 s 2-7-5-1, (log10 s, r)->PD 2-5-3-1"

    def __init__(self, weights: dict[str, Any] | None = None) -> None:
        weights = weights if weights is not None else load_weights()
        super().__init__(weights)
        self.pd_net: TanhNetwork = _network(weights, "ann_log.pd")
        self.pd_params = self.pd_net.n_params

    def pd(self, signature: Any, range_km: Any) -> FloatArray:
        """Network output PD on (log10 s, r)."""
        out: FloatArray = self.pd_net([log10_signature(signature), range_km])
        return out

    def _pd_expr(self, signature: Any, range_km: Any) -> Any:
        return self.pd_net([log10_signature(signature), range_km])


class PhysicsAnnGuidance(_LogSignatureGuidance):
    """``ann_log``'s signature network with a monotone PD(rho) (``ann_physics``)."""

    name = "ann_physics"
    description = "ann_log signature, monotone PD(rho = r s^-1/4)"
    monotone_by_construction = True  # PD's bounds and monotonicity, and s's symmetry, by form

    def __init__(self, weights: dict[str, Any] | None = None) -> None:
        weights = weights if weights is not None else load_weights()
        super().__init__(weights)
        self.detection: MonotoneDetection = _network(weights, "ann_physics.pd")
        self.pd_params = self.detection.n_params

    def pd(self, signature: Any, range_km: Any) -> FloatArray:
        """Monotone PD of ln(rho)."""
        out: FloatArray = self.detection(log_rho(signature, range_km))
        return out

    def _pd_expr(self, signature: Any, range_km: Any) -> Any:
        return self.detection(log_rho(signature, range_km))
