"""The packaged tables against the paper's printed values, and the reference interpolation rule."""

from __future__ import annotations

import numpy as np
import pytest

from planner.guidance import load_guidance
from planner.tables import load_detection_table, load_signature_table

# Table 1 typed in again from the paper (rows +90 ... -90, columns 0, 30, 31, 159, 160, 180 deg).
PRINTED_SIGNATURE: dict[int, list[float]] = {
    90: [1, 1, 1, 1, 1, 1],
    45: [5e-3, 5e-3, 1, 1, 5e-3, 5e-3],
    20: [5e-4, 5e-4, 5e-1, 5e-1, 5e-4, 5e-4],
    0: [5e-5, 5e-5, 5e-1, 5e-1, 5e-5, 5e-5],
    -20: [5e-4, 5e-4, 5e-1, 5e-1, 5e-4, 5e-4],
    -45: [5e-3, 5e-3, 1, 1, 5e-3, 5e-3],
    -90: [1, 1, 1, 1, 1, 1],
}
PRINTED_AZIMUTH_DEG: list[float] = [0, 30, 31, 159, 160, 180]
# Table 2: rows s, columns PD = 0.99, 0.50, 0.10, 0.01.
PRINTED_RANGES: dict[float, list[float]] = {
    1.0: [275.0, 348.2, 402.1, 475.2],
    1e-1: [154.6, 195.8, 226.1, 267.2],
    1e-2: [87.0, 110.1, 127.2, 150.3],
    1e-3: [48.9, 61.9, 71.5, 84.5],
    1e-4: [27.5, 34.8, 40.2, 47.5],
    1e-5: [15.5, 19.6, 22.6, 26.7],
    1e-6: [8.7, 11.0, 12.7, 15.0],
}
PRINTED_PD = [0.99, 0.50, 0.10, 0.01]


def test_signature_table_is_as_printed() -> None:
    table = load_signature_table()
    assert list(table.abs_azimuth_deg) == PRINTED_AZIMUTH_DEG
    for i, elev in enumerate(table.elevation_deg):
        assert list(table.signature[i]) == PRINTED_SIGNATURE[int(elev)]


def test_detection_table_is_as_printed() -> None:
    table = load_detection_table()
    assert list(table.pd) == PRINTED_PD
    for i, sig in enumerate(table.signature):
        assert list(table.range_km[i]) == PRINTED_RANGES[float(sig)]


def test_table_model_reproduces_every_signature_entry_for_both_signs() -> None:
    model = load_guidance("table")
    for elev, row in PRINTED_SIGNATURE.items():
        for azim, value in zip(PRINTED_AZIMUTH_DEG, row, strict=True):
            for sign in (1, -1):
                got = model.signature(np.radians(elev), np.radians(sign * azim))
                assert float(got) == value, (elev, sign * azim)


def test_table_model_reproduces_every_detection_entry() -> None:
    model = load_guidance("table")
    for sig, ranges in PRINTED_RANGES.items():
        for r, pd in zip(ranges, PRINTED_PD, strict=True):
            assert float(model.pd(sig, r)) == pd, (sig, r)


def test_radar_equation_holds_within_quarter_percent() -> None:
    # docs/facts.md, Table 2: r_PD(s) = r_PD(1) s^(1/4) to within 0.25 %.
    table = load_detection_table()
    top = table.range_km[table.signature == 1.0][0]
    predicted = top[None, :] * table.signature[:, None] ** 0.25
    assert np.max(np.abs(table.range_km / predicted - 1)) < 0.0025


@pytest.mark.parametrize(
    ("elev_deg", "azim_deg", "expected"),
    [
        (10.0, 0.0, np.sqrt(5e-5 * 5e-4)),  # halfway between rows: geometric mean
        (0.0, 30.5, np.sqrt(5e-5 * 5e-1)),  # halfway through the 30/31 jump
        (0.0, -159.5, np.sqrt(5e-1 * 5e-5)),
        (-32.5, 100.0, np.sqrt(5e-1 * 1.0)),
        (-67.5, 170.0, np.sqrt(5e-3 * 1.0)),
        (0.0, 200.0, 5e-5),  # wraps to -160 deg
    ],
)
def test_reference_signature_interpolates_log_linearly(
    elev_deg: float, azim_deg: float, expected: float
) -> None:
    got = float(load_guidance("table").signature(np.radians(elev_deg), np.radians(azim_deg)))
    assert got == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    ("signature", "range_km", "expected"),
    [
        (1e-4, 5.0, 0.99),  # inside r_0.99
        (1e-4, (27.5 + 34.8) / 2, (0.99 + 0.50) / 2),  # linear in range between columns
        (1e-4, 47.6, 0.0),  # past r_0.01
        (10**-4.5, (22.6 + 40.2) / 2, 0.10),  # column range linear in log10 s
        (5.0, 275.0, 0.99),  # s clamped to 1
        (1e-9, 15.0, 0.01),  # s clamped to 1e-6
    ],
)
def test_reference_pd_rule(signature: float, range_km: float, expected: float) -> None:
    got = float(load_guidance("table").pd(signature, range_km))
    assert got == pytest.approx(expected, rel=1e-12, abs=1e-15)
