"""The guidance report: fit measures, physical sanity claims, JSON shape, CLI and plots."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from planner.guidance import GUIDANCE_NAMES, load_guidance
from planner.guidance.report import SanityGrids, build_report, default_grids
from service.cli import main


@pytest.fixture(scope="module")
def report() -> dict[str, Any]:
    return build_report()


def test_report_figures_are_the_models_own(report: dict[str, Any]) -> None:
    """Every figure of the report, recomputed here from the tables and the model itself."""
    from planner.tables import load_detection_table, load_signature_table

    elev, azim, s_table = load_signature_table().samples()
    sig, rng_km, pd_table = load_detection_table().samples()
    assert set(report["models"]) == set(GUIDANCE_NAMES)
    for name, entry in report["models"].items():
        model = load_guidance(name)
        assert entry["signature"]["params"] == model.signature_params
        assert entry["pd"]["params"] == model.pd_params
        s = model.signature(np.radians(elev), np.radians(azim))
        err = np.log10(np.clip(s, 1e-6, 1.0)) - np.log10(s_table)
        assert entry["signature"]["samples"] == s_table.size == 77
        assert entry["signature"]["rmse_log10"] == pytest.approx(
            float(np.sqrt(np.mean(err**2))), rel=1e-9, abs=1e-15
        )
        assert entry["signature"]["max_abs_log10"] == pytest.approx(
            float(np.max(np.abs(err))), rel=1e-9, abs=1e-15
        )
        pd_err = model.pd(sig, rng_km) - pd_table
        assert entry["pd"]["samples"] == pd_table.size == 28
        assert entry["pd"]["rmse"] == pytest.approx(
            float(np.sqrt(np.mean(pd_err**2))), rel=1e-9, abs=1e-15
        )
        assert entry["pd"]["max_abs"] == pytest.approx(
            float(np.max(np.abs(pd_err))), rel=1e-9, abs=1e-15
        )
    # The paper's parameter counts (FACTS 9: 67 and 37 with output biases; 99 and 210 B-spline).
    assert report["models"]["ann"]["signature"]["params"] == 67
    assert report["models"]["ann"]["pd"]["params"] == 37
    assert report["models"]["bspline"]["signature"]["params"] == 99
    assert report["models"]["bspline"]["pd"]["params"] == 210


def test_reference_model_is_exact_and_sane(report: dict[str, Any]) -> None:
    table = report["models"]["table"]
    assert table["signature"]["max_abs_log10"] == 0.0 and table["pd"]["max_abs"] == 0.0
    assert not any(v["violated"] for k, v in table["sanity"].items() if k != "off_sample")


@pytest.mark.parametrize("name", ["ann_physics"])
def test_physics_model_is_sane_by_construction(name: str, report: dict[str, Any]) -> None:
    sanity = report["models"][name]["sanity"]
    assert not any(v["violated"] for k, v in sanity.items() if k != "off_sample")


@pytest.mark.parametrize("name", GUIDANCE_NAMES)
def test_report_does_not_miss_violations_off_its_grid(name: str, report: dict[str, Any]) -> None:
    """Where the report says a property holds, it holds on a shifted, finer random grid too;
    where it says one is broken, the model breaks it by the reported amount at the reported point
    (the paper's ``ann`` breaks every one, so this is what its case checks)."""
    model = load_guidance(name)
    gen = np.random.default_rng(7)
    claims = report["models"][name]["sanity"]
    sig = np.sort(10 ** gen.uniform(-6, 0, 60))
    rng_km = np.sort(gen.uniform(0.5, 500, 3000))
    pd = model.pd(sig[:, None], rng_km[None, :])
    tol = 1e-9
    if not claims["pd_below_0"]["violated"]:
        assert pd.min() >= -tol
    if not claims["pd_above_1"]["violated"]:
        assert pd.max() <= 1 + tol
    if not claims["pd_increasing_in_range"]["violated"]:
        assert np.diff(pd, axis=1).max() <= tol
    if not claims["pd_decreasing_in_signature"]["violated"]:
        assert np.diff(pd, axis=0).min() >= -tol
    elev = gen.uniform(-np.pi / 2, np.pi / 2, 2000)
    azim = gen.uniform(0, np.pi, 2000)
    if not claims["signature_asymmetry_abs"]["violated"]:
        np.testing.assert_allclose(
            model.signature(elev, azim), model.signature(elev, -azim), atol=tol
        )
    # Each broken claim that names a single point: its worst amount, there.
    pointwise: dict[str, Callable[[dict[str, float]], Any]] = {
        "pd_below_0": lambda at: -model.pd(at["signature"], at["range_km"]),
        "pd_above_1": lambda at: model.pd(at["signature"], at["range_km"]) - 1.0,
        "signature_nonpositive": lambda at: (
            -model.signature(np.radians(at["elevation_deg"]), np.radians(at["azimuth_deg"]))
        ),
        "signature_asymmetry_abs": lambda at: abs(
            model.signature(np.radians(at["elevation_deg"]), np.radians(at["azimuth_deg"]))
            - model.signature(np.radians(at["elevation_deg"]), -np.radians(at["azimuth_deg"]))
        ),
    }
    for claim, amount in pointwise.items():
        if claims[claim]["violated"]:
            assert float(amount(claims[claim]["at"])) == pytest.approx(
                claims[claim]["worst"], rel=1e-9
            ), claim
            assert claims[claim]["count"] >= 1
    if name == "ann":
        assert all(claims[claim]["violated"] for claim in pointwise)


def test_report_locates_a_known_violation() -> None:
    """The bspline PD overshoots 1 near s = 1 (the paper's overfitting); the report says where."""
    grids = default_grids()
    report = build_report(
        ("bspline",),
        SanityGrids(
            grids.elevation_deg[::5], grids.azimuth_deg[::5], grids.signature, grids.range_km
        ),
    )
    above = report["models"]["bspline"]["sanity"]["pd_above_1"]
    model = load_guidance("bspline")
    at = above["at"]
    assert above["violated"]
    assert float(model.pd(at["signature"], at["range_km"])) - 1 == pytest.approx(
        above["worst"], rel=1e-12
    )


def test_paper_fit_measures_are_met(report: dict[str, Any]) -> None:
    """The paper: ANN training error 'on the order of 1e-6' (s) and '1e-7' (PD), sums of squares;
    B-spline 'on the order of 1e-7'. Measured here at the table entries."""
    m = report["models"]
    assert m["ann"]["signature"]["sse"] < 1e-6
    assert m["ann"]["pd"]["sse"] < 2e-7  # "on the order of 1e-7"
    assert m["ann_log"]["signature"]["sse"] < 1e-6
    assert m["ann_log"]["pd"]["sse"] < 1e-7
    assert m["bspline"]["signature"]["sse"] < 1e-7
    assert m["bspline"]["pd"]["sse"] < 1e-7


def test_cli_report_json_and_plots(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["guidance", "report", "--json", "--plot", str(tmp_path)]) == 0
    document = json.loads(capsys.readouterr().out)
    assert set(document["models"]) == set(GUIDANCE_NAMES)
    pngs = sorted(tmp_path.glob("*.png"))
    assert len(pngs) == len(GUIDANCE_NAMES) + 2
    for png in pngs:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
