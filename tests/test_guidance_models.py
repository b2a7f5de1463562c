"""Every guidance model: architecture, CasADi vs numpy, exact derivatives vs finite differences."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import numdifftools as nd
import numpy as np
import pytest

from planner.guidance import GUIDANCE_NAMES, load_guidance
from planner.guidance.ann import LogAnnGuidance, PaperAnnGuidance
from planner.guidance.bspline import BSplineGuidance

MODELS = list(GUIDANCE_NAMES)


def _signature_points(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(-np.pi / 2 * 0.99, np.pi / 2 * 0.99, n), rng.uniform(
        -np.pi * 0.999, np.pi * 0.999, n
    )


def _pd_points(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    return 10 ** rng.uniform(-5.9, -0.05, n), rng.uniform(9.0, 470.0, n)


def test_paper_architectures_and_counts() -> None:
    ann = load_guidance("ann")
    assert isinstance(ann, PaperAnnGuidance)
    assert ann.signature_net.architecture == "2-7-5-1" and ann.signature_params == 67
    assert ann.pd_net.architecture == "2-5-3-1" and ann.pd_params == 37
    log = load_guidance("ann_log")
    assert isinstance(log, LogAnnGuidance)
    assert (log.signature_net.architecture, log.pd_net.architecture) == ("2-7-5-1", "2-5-3-1")
    for name in ("bspline", "bspline_literal"):
        spline = load_guidance(name)
        assert (spline.signature_params, spline.pd_params) == (99, 210)
    b = load_guidance("bspline")
    assert isinstance(b, BSplineGuidance)
    assert b.signature_spline.coefficients.shape == (9, 11)  # cubic in elevation, linear in azimuth
    assert b.pd_spline.coefficients.shape == (7, 30)  # linear in s, cubic in range
    assert b.signature_spline.orders == (4, 2) and b.pd_spline.orders == (2, 4)


@pytest.mark.parametrize("name", MODELS)
def test_casadi_matches_numpy(name: str, rng: np.random.Generator) -> None:
    model = load_guidance(name)
    elev, azim = _signature_points(rng, 200)
    sym = np.asarray(model.signature_function(elev[None, :], azim[None, :])).ravel()
    np.testing.assert_allclose(sym, model.signature(elev, azim), rtol=1e-10, atol=1e-10)
    sig, rng_km = _pd_points(rng, 200)
    sym = np.asarray(model.pd_function(sig[None, :], rng_km[None, :])).ravel()
    np.testing.assert_allclose(sym, model.pd(sig, rng_km), rtol=1e-10, atol=1e-10)


def _check_gradient(
    function: ca.Function, numpy_fn: Callable[..., Any], point: np.ndarray, scale: np.ndarray
) -> None:
    """CasADi's exact gradient against finite differences of the numpy model.

    Derivatives are taken along ``x = point + scale * u`` (``scale = s`` makes the signature
    direction relative). The reference is numdifftools' adaptive Richardson-extrapolated central
    difference, which also estimates its own error; the tolerance is 1e-6 relative plus that
    error estimate (needed where a model's evaluation is noisy, e.g. the raw-s network's large
    first-layer weights) plus 1e-10 absolute (where a model is saturated flat).
    """
    mx = ca.MX.sym("x", 2)
    grad = ca.Function("g", [mx], [ca.gradient(function(mx[0], mx[1]), mx)])
    exact = np.asarray(grad(point)).ravel() * scale
    result = nd.Gradient(lambda u: float(numpy_fn(*(point + scale * u))), full_output=True)(
        np.zeros(2)
    )
    fd, fd_error = np.asarray(result.estimate), np.asarray(result.error_estimate).ravel()
    assert np.all(np.abs(exact - fd) <= 1e-6 * np.abs(fd) + fd_error + 1e-10), (point, exact, fd)


@pytest.mark.parametrize("name", MODELS)
def test_signature_gradient_matches_finite_differences(name: str, rng: np.random.Generator) -> None:
    model = load_guidance(name)
    elev, azim = _signature_points(rng, 25)
    for p in np.stack([elev, azim], 1):
        _check_gradient(model.signature_function, model.signature, p, np.ones(2))


@pytest.mark.parametrize("name", MODELS)
def test_pd_gradient_matches_finite_differences(name: str, rng: np.random.Generator) -> None:
    model = load_guidance(name)
    sig, rng_km = _pd_points(rng, 25)
    for p in np.stack([sig, rng_km], 1):
        _check_gradient(model.pd_function, model.pd, p, np.array([p[0], 1.0]))


def test_unknown_model_is_rejected_with_the_known_names() -> None:
    with pytest.raises(ValueError, match=r"unknown model 'nope'.*'table'.*'ann'"):
        load_guidance("nope")


@pytest.mark.parametrize("name", MODELS)
def test_models_evaluate_vectorised_with_broadcasting(name: str) -> None:
    model = load_guidance(name)
    elev = np.radians(np.array([[-30.0], [-10.0]]))
    azim = np.radians(np.array([0.0, 90.0, 170.0]))
    assert model.signature(elev, azim).shape == (2, 3)
    assert model.pd(np.array([1e-4, 1e-2])[:, None], np.array([20.0, 40.0, 60.0])).shape == (2, 3)
