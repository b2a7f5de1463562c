"""Seeded training is reproducible, and what it writes loads into the numpy/CasADi models."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("torch")

from planner.guidance.ann import PhysicsAnnGuidance, load_weights
from planner.guidance.training import TrainingConfig, train_all, write_weights

QUICK = TrainingConfig(seed=3, restarts=1, max_evaluations=60)
KEYS = ["ann.signature", "ann_log.signature", "ann_physics.pd"]


def _parameters(entry: dict[str, Any]) -> np.ndarray:
    if entry["kind"] == "tanh_mlp":
        values = [np.ravel(layer[k]) for layer in entry["layers"] for k in ("weight", "bias")]
    else:
        values = [np.ravel(entry[k]) for k in ("weight", "slope", "center")]
    return np.concatenate(values)


def test_training_is_reproducible() -> None:
    """Same seed, same weights. Not bitwise: torch's BLAS may sum in another order from run to run
    (memory alignment), which moves the last digits (seen: 1e-13 relative); 1e-8 allows for that
    and for its growth over the optimiser's iterations, and is far below any difference a seed
    change makes."""
    first = train_all(QUICK, only=KEYS)
    second = train_all(QUICK, only=KEYS)
    other_seed = train_all(TrainingConfig(seed=4, restarts=1, max_evaluations=60), only=KEYS)
    for key in KEYS:
        a, b = _parameters(first["networks"][key]), _parameters(second["networks"][key])
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-10)
        c = _parameters(other_seed["networks"][key])
        assert np.max(np.abs(a - c)) > 1e-3


def test_trained_weights_round_trip_through_the_file(tmp_path: Path) -> None:
    document = train_all(QUICK, only=KEYS)
    path = tmp_path / "weights.json"
    write_weights(document, path)
    model = PhysicsAnnGuidance(load_weights(str(path)))
    pd = model.pd(np.array([1e-4, 1e-2]), np.array([30.0, 100.0]))
    assert np.all((pd >= 0) & (pd <= 0.99))
    # The monotone PD's mixture weights sum to one, so PD -> 0.99 near the radar.
    assert float(model.detection.weight.sum()) == pytest.approx(1.0, abs=1e-12)
