"""Training the guidance networks with torch (the ``train`` extra); writes the shipped weights file.

Every network is trained full-batch in float64 by Levenberg-Marquardt (scipy ``least_squares``)
on the weighted residuals, with the network and its exact Jacobian computed by torch, from several
seeded initialisations (torch's default layer initialisation); the lowest weighted loss wins.
Inputs are scaled to [-1, 1] and the target standardised during training; both affine maps are
folded into the first and last layers afterwards, so the shipped networks take raw features and
keep the paper's parameter counts.

Data sets (all derived from Tables 1-2; "reference" means the reference evaluator's interpolation):

``ann.signature``   the 77 entries of Table 1 (both signs of azimuth), as the paper.
``ann.pd``          the 28 entries of Table 2, as the paper (37 parameters for 28 samples: the
                    fit is exact at the entries and unconstrained between them; the report
                    measures what that does off the samples).
``ann_log.*``       table entries (weight 1e4 for s, 1e6 for PD) plus reference samples on a
                    dense grid (weight 1), in log10 s.
``ann_physics.pd``  table entries (weight 1e6) and reference samples, as a function of ln(rho).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import platform
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planner.arrays import FloatArray
from planner.detection import PD_CAP
from planner.guidance.ann import (
    MonotoneDetection,
    TanhNetwork,
    log10_signature,
    log_rho,
    log_signature_features,
    paper_signature_features,
)
from planner.guidance.table import TableGuidance
from planner.tables import load_detection_table, load_signature_table

#: Weight of a table entry against one reference sample between entries. The dense samples keep a
#: network sane between the entries; the weights are chosen so that the fit at the entries still
#: beats the paper's training error (1e-6 for s, 1e-7 for PD, sums of squares).
TABLE_WEIGHT = 1e4
PD_TABLE_WEIGHT = 1e6


@dataclass(frozen=True)
class TrainingConfig:
    """Optimiser settings shared by all networks.

    Attributes
    ----------
    seed
        Base seed; restart ``k`` uses ``seed + k``.
    restarts
        Number of seeded initialisations per network.
    max_evaluations
        Residual evaluations allowed to one Levenberg-Marquardt run.
    """

    seed: int = 0
    restarts: int = 8
    max_evaluations: int = 2000


@dataclass(frozen=True)
class Dataset:
    """Weighted regression samples: ``features`` (n, d) -> ``target`` (n,)."""

    features: FloatArray
    target: FloatArray
    weight: FloatArray


def _stack(parts: Iterable[tuple[list[Any], FloatArray, float]]) -> Dataset:
    feats, targets, weights = [], [], []
    for columns, target, weight in parts:
        feats.append(np.stack([np.ravel(np.asarray(c, dtype=float)) for c in columns], axis=-1))
        targets.append(np.ravel(target))
        weights.append(np.full(np.size(target), weight))
    return Dataset(np.concatenate(feats), np.concatenate(targets), np.concatenate(weights))


def _reference_signature_grid() -> tuple[FloatArray, FloatArray, FloatArray]:
    # Half the azimuth range: the log model's features are even in azimuth.
    elev = np.radians(np.arange(-90.0, 90.0 + 1e-9, 10.0))
    azim = np.radians(
        np.unique(
            np.concatenate(
                [np.arange(0.0, 180.0 + 1e-9, 5.0), load_signature_table().abs_azimuth_deg]
            )
        )
    )
    e, a = np.meshgrid(elev, azim, indexing="ij")
    return e.ravel(), a.ravel(), TableGuidance().signature(e, a).ravel()


def _reference_pd_grid(log10_s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    r = np.arange(2.0, 500.0 + 1e-9, 5.0)
    s, rr = np.meshgrid(10.0**log10_s, r, indexing="ij")
    return s.ravel(), rr.ravel(), TableGuidance().pd(s, rr).ravel()


def datasets() -> dict[str, Dataset]:
    """Return the training data of every network, keyed like the weights file."""
    sig_e_deg, sig_a_deg, sig_s = load_signature_table().samples()
    sig_e, sig_a = np.radians(sig_e_deg), np.radians(sig_a_deg)
    pd_s, pd_r, pd_p = load_detection_table().samples()
    ref_e, ref_a, ref_s = _reference_signature_grid()
    grid_s, grid_r, grid_p = _reference_pd_grid(np.arange(-6.0, 1e-9, 0.5))
    return {
        "ann.signature": _stack([(paper_signature_features(sig_e, sig_a), sig_s, 1.0)]),
        "ann.pd": _stack([([pd_s, pd_r], pd_p, 1.0)]),
        "ann_log.signature": _stack(
            [
                (log_signature_features(sig_e, sig_a), np.log10(sig_s), TABLE_WEIGHT),
                (log_signature_features(ref_e, ref_a), np.log10(ref_s), 1.0),
            ]
        ),
        "ann_log.pd": _stack(
            [
                ([log10_signature(pd_s), pd_r], pd_p, PD_TABLE_WEIGHT),
                ([log10_signature(grid_s), grid_r], grid_p, 1.0),
            ]
        ),
        "ann_physics.pd": _stack(
            [
                ([log_rho(pd_s, pd_r)], pd_p, PD_TABLE_WEIGHT),
                ([log_rho(grid_s, grid_r)], grid_p, 1.0),
            ]
        ),
    }


@dataclass(frozen=True)
class StepHint:
    """A first-layer unit initialised as a steep step of one feature (raw units).

    The table's jumps of four decades within 1 deg of azimuth need tanh units with slopes of
    hundreds in normalised input; from the default small initialisation no local optimiser gets
    there, so the units that must model a jump start as that jump and training refines them.
    """

    feature: int
    at: float
    width: float


@dataclass(frozen=True)
class NetworkSpec:
    """How one network is trained.

    Hidden layer sizes (the paper's: 7-5 for s, 5-3 for PD), step-initialised units, and
    per-network overrides of the optimiser budget (evaluations per restart, restarts, seed offset).
    """

    hidden: tuple[int, ...]
    steps: tuple[StepHint, ...] = ()
    max_evaluations: int | None = None
    restarts: int | None = None
    seed_offset: int = 0


_JUMPS_DEG = (30.5, 159.5)
_AZIMUTH_STEPS = tuple(
    StepHint(1, float(np.radians(sign * a)), float(np.radians(0.5)))
    for a in _JUMPS_DEG
    for sign in (1, -1)
)
_COS_AZIMUTH_STEPS = tuple(
    StepHint(
        1, float(np.cos(np.radians(a))), float(np.cos(np.radians(a - 0.5)) - np.cos(np.radians(a)))
    )
    for a in _JUMPS_DEG
)
# Raw s spans six decades: units stepping between decades let the net tell 1e-6 from 1e-5.
_SIGNATURE_DECADE_STEPS = tuple(
    StepHint(0, 10.0 ** (k + 0.5), 10.0 ** (k + 0.5)) for k in (-6, -5, -4, -3)
)

NETWORKS: dict[str, NetworkSpec] = {
    "ann.signature": NetworkSpec((7, 5), _AZIMUTH_STEPS),
    # 37 parameters for 28 samples on raw s: LM/TRF needs a long run to get to the paper's 1e-7
    # (measured: best SSE 2.9e-4 after 2,000 evaluations per restart, 1.0e-7 after 20,000).
    "ann.pd": NetworkSpec(
        (5, 3), _SIGNATURE_DECADE_STEPS, max_evaluations=20000, restarts=12, seed_offset=100
    ),
    "ann_log.signature": NetworkSpec((7, 5), _COS_AZIMUTH_STEPS),
    "ann_log.pd": NetworkSpec((5, 3)),
}
MONOTONE_TERMS = 4


def _least_squares(
    torch: Any,
    predict: Callable[[Any], Any],
    theta0: FloatArray,
    target: FloatArray,
    weight: FloatArray,
    config: TrainingConfig,
    method: str = "lm",
) -> tuple[FloatArray, float]:
    """Weighted nonlinear least squares with the exact Jacobian from torch autograd.

    Levenberg-Marquardt (``"lm"``) is the classical trainer for small networks on sum-of-squares
    errors (the paper's Eq. 18); first-order methods stall orders of magnitude above it on these
    data. ``"trf"`` (trust region reflective) suits the saturating sigmoid sum, where an early LM
    step into the flat tails ends the run on its gradient test.
    """
    from scipy.optimize import least_squares

    y = torch.tensor(target, dtype=torch.float64)
    sqrt_w = torch.tensor(np.sqrt(weight), dtype=torch.float64)

    def residual_t(theta: Any) -> Any:
        return sqrt_w * (predict(theta) - y)

    def residual(theta: FloatArray) -> FloatArray:
        with torch.no_grad():
            out: FloatArray = residual_t(torch.tensor(theta, dtype=torch.float64)).numpy()
        return out

    def jacobian(theta: FloatArray) -> FloatArray:
        # Forward mode: one pass per parameter (tens), not one per residual (thousands).
        jac = torch.autograd.functional.jacobian(
            residual_t,
            torch.tensor(theta, dtype=torch.float64),
            vectorize=True,
            strategy="forward-mode",
        )
        out: FloatArray = jac.detach().numpy()
        return out

    if target.size < theta0.size:
        method = "trf"  # MINPACK's LM needs at least as many residuals as parameters
    result = least_squares(
        residual,
        theta0,
        jac=jacobian,
        method=method,
        xtol=1e-15,
        ftol=1e-15,
        gtol=1e-15,
        max_nfev=config.max_evaluations,
    )
    loss = float(np.sum(result.fun**2))
    return np.asarray(result.x, dtype=float), loss if np.isfinite(loss) else float("inf")


def _unflatten(theta: Any, sizes: list[int]) -> list[tuple[Any, Any]]:
    layers, at = [], 0
    for n_in, n_out in itertools.pairwise(sizes):
        w = theta[at : at + n_in * n_out].reshape(n_out, n_in)
        at += n_in * n_out
        b = theta[at : at + n_out]
        at += n_out
        layers.append((w, b))
    return layers


def train_tanh_network(
    data: Dataset, spec: NetworkSpec, config: TrainingConfig
) -> tuple[TanhNetwork, dict[str, Any]]:
    """Train a tanh network on ``data`` and fold the normalisation into it.

    Returns
    -------
    network, info
        The best network over the restarts and a dict with its weighted loss (normalised units)
        and the losses of all restarts.
    """
    import torch

    x_lo, x_hi = data.features.min(axis=0), data.features.max(axis=0)
    x_mid, x_half = (x_hi + x_lo) / 2, np.maximum((x_hi - x_lo) / 2, 1e-12)
    y_mean = float(np.average(data.target, weights=data.weight))
    y_std = float(np.std(data.target)) or 1.0
    x = torch.tensor((data.features - x_mid) / x_half, dtype=torch.float64)
    sizes = [data.features.shape[1], *spec.hidden, 1]

    def predict(theta: Any) -> Any:
        h = x
        layers = _unflatten(theta, sizes)
        for k, (w, b) in enumerate(layers):
            h = h @ w.T + b
            if k < len(layers) - 1:
                h = torch.tanh(h)
        return h[:, 0]

    best: tuple[float, FloatArray] = (float("inf"), np.zeros(0))
    losses = []
    if spec.max_evaluations is not None:
        config = dataclasses.replace(config, max_evaluations=spec.max_evaluations)
    if spec.restarts is not None:
        config = dataclasses.replace(config, restarts=spec.restarts)
    for restart in range(config.restarts):
        torch.manual_seed(config.seed + spec.seed_offset + restart)
        # torch's default Linear initialisation, flattened layer by layer as _unflatten reads it.
        init = [torch.nn.Linear(a, b, dtype=torch.float64) for a, b in itertools.pairwise(sizes)]
        with torch.no_grad():
            for unit, step in enumerate(spec.steps):
                # tanh(2 (x - at) / width): from -0.96 to +0.96 across the jump, in normalised x.
                slope = 2.0 * x_half[step.feature] / step.width
                init[0].weight[unit] = 0.0
                init[0].weight[unit, step.feature] = slope
                init[0].bias[unit] = -slope * (step.at - x_mid[step.feature]) / x_half[step.feature]
        theta0 = torch.cat([torch.cat([m.weight.detach().ravel(), m.bias.detach()]) for m in init])
        target = (data.target - y_mean) / y_std
        theta, loss = _least_squares(torch, predict, theta0.numpy(), target, data.weight, config)
        losses.append(loss)
        if loss < best[0]:
            best = (loss, theta)
    layers = _unflatten(best[1], sizes)
    weights = [np.array(w, dtype=float) for w, _ in layers]
    biases = [np.array(b, dtype=float) for _, b in layers]
    # Fold x_n = (x - mid) / half into layer 1 and y = y_n * std + mean into the output layer.
    weights[0] = weights[0] / x_half
    biases[0] = biases[0] - weights[0] @ x_mid
    weights[-1] = weights[-1] * y_std
    biases[-1] = biases[-1] * y_std + y_mean
    network = TanhNetwork(tuple(weights), tuple(biases))
    return network, {"weighted_loss_normalised": best[0], "restart_losses": losses}


def train_monotone_detection(
    data: Dataset, config: TrainingConfig, terms: int = MONOTONE_TERMS
) -> tuple[MonotoneDetection, dict[str, Any]]:
    """Fit PD = 0.99 sum_j softmax(theta)_j sigmoid(softplus(phi_j) (b_j - ln rho))."""
    import torch

    log_r = torch.tensor(data.features[:, 0], dtype=torch.float64)
    centre = float(np.median(data.features[:, 0]))

    def unpack(p: Any) -> tuple[Any, Any, Any]:
        return (
            torch.softmax(p[:terms], 0),
            torch.nn.functional.softplus(p[terms : 2 * terms]),
            p[2 * terms :],
        )

    def predict(p: Any) -> Any:
        c, a, b = unpack(p)
        return PD_CAP * torch.sum(c * torch.sigmoid(a * (b - log_r[:, None])), dim=1)

    best: tuple[float, FloatArray] = (float("inf"), np.zeros(0))
    losses = []
    for restart in range(config.restarts):
        torch.manual_seed(config.seed + restart)
        p0 = torch.cat(
            [
                torch.zeros(terms, dtype=torch.float64),
                torch.rand(terms, dtype=torch.float64) * 3 + 2,
                centre + 0.3 * torch.randn(terms, dtype=torch.float64),
            ]
        )
        p, loss = _least_squares(
            torch, predict, p0.numpy(), data.target, data.weight, config, method="trf"
        )
        losses.append(loss)
        if loss < best[0]:
            best = (loss, p)
    c, a, b = (t.numpy().copy() for t in unpack(torch.tensor(best[1], dtype=torch.float64)))
    return MonotoneDetection(c, a, b, PD_CAP), {"weighted_loss": best[0], "restart_losses": losses}


def train_all(
    config: TrainingConfig | None = None,
    progress: Callable[[str], None] | None = None,
    only: Iterable[str] | None = None,
) -> dict[str, Any]:
    """Train every network and return the weights-file document.

    Parameters
    ----------
    config
        Optimiser settings (default :class:`TrainingConfig`).
    progress
        Called with each network's key after it is trained.
    only
        Train only these keys (tests use it to keep runs short).
    """
    import torch

    config = config or TrainingConfig()
    torch.set_num_threads(1)  # one reduction order per run (reruns still differ at ~1e-13)
    torch.use_deterministic_algorithms(True)
    all_data = datasets()
    keys = list(only) if only is not None else list(all_data)
    networks: dict[str, Any] = {}
    started = time.perf_counter()
    for key in keys:
        t0 = time.perf_counter()
        if key in NETWORKS:
            net, info = train_tanh_network(all_data[key], NETWORKS[key], config)
            entry: dict[str, Any] = net.to_json()
        else:
            mono, info = train_monotone_detection(all_data[key], config)
            entry = mono.to_json()
        spec = NETWORKS.get(key)
        entry["training"] = {
            "seed": config.seed + (spec.seed_offset if spec else 0),
            "restarts": (spec.restarts if spec else None) or config.restarts,
            "max_evaluations": (spec.max_evaluations if spec else None) or config.max_evaluations,
            **info,
            "samples": int(all_data[key].target.size),
            "seconds": round(time.perf_counter() - t0, 2),
        }
        networks[key] = entry
        if progress:
            progress(key)
    return {
        "format": 1,
        "trained_with": {
            "torch": torch.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
            "config": config.__dict__,
            "seconds": round(time.perf_counter() - started, 2),
        },
        "networks": networks,
    }


def write_weights(document: dict[str, Any], path: Path) -> None:
    """Write a weights document as JSON (floats as shortest round-trip repr)."""
    path.write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
