"""The guidance report: fit measures, physical sanity claims, JSON shape, CLI and plots."""

from __future__ import annotations

import json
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


def test_report_json_shape(report: dict[str, Any]) -> None:
    assert set(report["models"]) == set(GUIDANCE_NAMES)
    for entry in report["models"].values():
        assert isinstance(entry["signature"]["params"], int)
        for key in ("rmse_log10", "max_abs_log10"):
            assert isinstance(entry["signature"][key], float)
        assert isinstance(entry["pd"]["params"], int)
        for key in ("rmse", "max_abs"):
            assert isinstance(entry["pd"][key], float)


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
    """Where the report says a property holds, it must also hold on a shifted, finer random grid."""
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
