"""Batch studies: drawing the variants, the summary and table, the API and the CLI.

The drawn variations are checked against their stated distributions, the summary against
quantiles computed by hand, the nominal route's column against the reference evaluator called
directly, and a batch interrupted by kill -9 against the variants it had already planned.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq
import pytest
from pydantic import ValidationError

from planner.evaluation import evaluate_track
from planner.scenario import load_scenario
from planner.study import (
    NOMINAL_ROUTE,
    ParquetUnavailableError,
    Variations,
    add_nominal_route,
    draw_variants,
    summarize,
    write_table,
)
from tests.conftest import AUTH, poll_status, served

FINAL = {"succeeded", "failed", "cancelled"}


def test_variants_are_seeded_and_drawn_from_the_stated_distributions() -> None:
    fig9 = load_scenario("fig9")
    variations = Variations(
        count=2001, seed=7, radar_sigma_km=4.0, speed_max_km_s=(0.2, 0.3),
        risk_weight=(100.0, 10_000.0), guidance=["ann_log", "bspline"],
    )  # fmt: skip
    variants = draw_variants(fig9, variations)
    assert variants[0].scenario == fig9 and variants[0].drawn == {}  # the nominal one
    again = draw_variants(fig9, variations)
    assert [v.drawn for v in again] == [v.drawn for v in variants]
    other = draw_variants(fig9, variations.model_copy(update={"seed": 8}))
    assert other[1].drawn != variants[1].drawn
    drawn = variants[1:]
    offsets = np.array([[v.drawn[f"radar_{k}_dn_km"] for k in range(3)] for v in drawn])
    # 2000 normal draws: the sample sigma is within 5 % of 4 km (its own error is ~1.6 %).
    assert np.allclose(offsets.std(axis=0), 4.0, rtol=0.05)
    assert np.allclose(offsets.mean(axis=0), 0.0, atol=0.3)
    moved = drawn[0].scenario.radars[1]
    offset = float(drawn[0].drawn["radar_1_dn_km"])
    assert moved.north_km == pytest.approx(fig9.radars[1].north_km + offset)
    speeds = np.array([v.scenario.vehicle.speed_max_km_s for v in drawn])
    assert 0.2 <= speeds.min() and speeds.max() <= 0.3 and abs(speeds.mean() - 0.25) < 0.005
    weights = np.log10([v.scenario.objective.risk_weight for v in drawn])
    assert 2.0 <= weights.min() and weights.max() <= 4.0 and abs(np.median(weights) - 3.0) < 0.1
    assert {v.scenario.guidance for v in drawn} == {"ann_log", "bspline"}


def test_variations_that_cannot_be_flown_are_refused_naming_the_field() -> None:
    with pytest.raises(ValidationError, match=r"speed_max_km_s: got \[0.3, 0.2\]"):
        Variations(count=3, speed_max_km_s=(0.3, 0.2))
    with pytest.raises(ValidationError, match="guidance: got \\['magic'\\]"):
        Variations(count=3, guidance=["magic"])
    with pytest.raises(ValueError, match=r"speed_max_km_s: got low 0\.1, expected more than"):
        draw_variants(load_scenario("fig9"), Variations(count=3, speed_max_km_s=(0.1, 0.2)))


def _row(variant: int, legs: list[float], ok: bool = True) -> dict[str, Any]:
    row: dict[str, Any] = {"variant": variant, "succeeded": ok, "expected_detections": sum(legs),
                           "mission_time_s": 100.0 + variant, "path_length_km": 10.0,
                           "planning_time_s": 0.1}  # fmt: skip
    for k, value in enumerate(legs):
        row[f"leg_{k}_expected_detections"] = value
        row[f"leg_{k}_time_s"] = 50.0
    return row


def test_the_summary_gives_quantiles_and_the_legs_that_move_with_the_radars() -> None:
    rng = np.random.default_rng(3)
    steady, moving = rng.uniform(0.99, 1.01, 50), rng.uniform(0.0, 4.0, 50)
    rows = [
        _row(i, [float(a), float(b)]) for i, (a, b) in enumerate(zip(steady, moving, strict=True))
    ]
    rows.append({"variant": 50, "succeeded": False, "error": "Infeasible"})
    summary = summarize(rows)
    assert summary["variants"] == 51 and summary["succeeded"] == 50 and summary["failed"] == 1
    total = steady + moving
    expected = np.quantile(total, [0.1, 0.5, 0.9])
    got = summary["expected_detections"]
    assert [got["p10"], got["p50"], got["p90"]] == pytest.approx(expected, rel=1e-12)
    legs = {leg["leg"]: leg for leg in summary["legs"]}
    spread = np.quantile(moving, 0.9) - np.quantile(moving, 0.1)
    assert legs[1]["spread"] == pytest.approx(spread, rel=1e-12)
    assert summary["sensitive_legs"] == [1]  # leg 0 spreads 0.02 of a median of ~3
    assert summary["nominal_route_expected_detections"] is None


def test_the_table_round_trips_through_csv_and_parquet(tmp_path: Path) -> None:
    rows = [_row(0, [1.0, 2.0]), {**_row(1, [0.5]), "guidance": "ann_log", "radar_0_dn_km": 1.5},
            {"variant": 2, "succeeded": False, "error": "Infeasible"}]  # fmt: skip
    csv = pa_csv.read_csv(write_table(rows, tmp_path / "t.csv", "csv")).to_pylist()
    parquet = pq.read_table(write_table(rows, tmp_path / "t.parquet", "parquet")).to_pylist()
    assert list(parquet[0])[:3] == ["variant", "radar_0_dn_km", "guidance"]
    for table in (csv, parquet):
        assert [r["variant"] for r in table] == [0, 1, 2]
        assert table[1]["radar_0_dn_km"] == 1.5 and table[0]["radar_0_dn_km"] is None
        assert table[0]["leg_1_expected_detections"] == 2.0 and table[2]["error"] == "Infeasible"
    with pytest.raises(ValueError, match="format: got 'xlsx'"):
        write_table(rows, tmp_path / "t.xlsx", "xlsx")


def test_parquet_without_pyarrow_is_refused_naming_the_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # an import of it now fails
    with pytest.raises(ParquetUnavailableError, match=r"pip install 'lowobs\[parquet\]'"):
        write_table([_row(0, [1.0])], tmp_path / "t.parquet", "parquet")
    assert (
        write_table([_row(0, [1.0])], tmp_path / "t.csv", "csv")
        .read_text()
        .startswith("variant,succeeded")
    )


def test_the_nominal_route_column_is_the_reference_evaluator_among_each_variants_radars(
    fig9_plan: Any,
) -> None:
    fig9 = load_scenario("fig9")
    variants = draw_variants(fig9, Variations(count=4, seed=2, radar_sigma_km=10.0))
    plan = fig9_plan.to_json()
    rows = [{"variant": v.index} for v in variants]
    add_nominal_route(rows, plan, variants)
    # Variant 0 is the nominal scenario: the column is the plan's own figure.
    assert rows[0][NOMINAL_ROUTE] == pytest.approx(fig9_plan.metrics.expected_detections, rel=1e-9)
    for row, variant in zip(rows[1:], variants[1:], strict=True):
        direct = evaluate_track(fig9_plan.samples, variant.scenario.radars, fig9.vehicle)
        assert row[NOMINAL_ROUTE] == pytest.approx(direct.expected_detections, rel=1e-12)
    assert len({round(r[NOMINAL_ROUTE], 6) for r in rows}) == 4  # the radars moved: it differs


def _post(client: Any, count: int, **variations: Any) -> str:
    drawn = {"count": count, "seed": 5, "radar_sigma_km": 3.0, **variations}
    body = {"scenario": load_scenario("fig7").model_dump(mode="json"), "variations": drawn}
    response = client.post("/v1/batches", json=body, headers=AUTH)
    assert response.status_code == 202, response.text
    assert response.headers["Location"] == f"/v1/batches/{response.json()['id']}"
    return str(response.json()["id"])


def test_a_batch_through_the_api_gives_its_table_summary_and_figure(tmp_path: Path) -> None:
    with served(tmp_path) as client:
        batch_id = _post(client, 6)
        batch = poll_status(client, f"/v1/batches/{batch_id}", FINAL, 180)
        assert batch["status"] == "succeeded", batch
        assert batch["progress"] == {"done": 6, "total": 6, "failed": 0}
        summary = batch["summary"]
        assert summary["variants"] == summary["succeeded"] == 6
        assert summary["nominal_route_expected_detections"]["n"] == 6
        csv = client.get(f"/v1/batches/{batch_id}/table?format=csv")
        assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
        lines = csv.text.strip().splitlines()
        assert len(lines) == 7 and lines[0].startswith("variant,radar_0_dn_km,radar_0_de_km")
        parquet = client.get(f"/v1/batches/{batch_id}/table?format=parquet")
        table = pq.read_table(__import__("io").BytesIO(parquet.content)).to_pylist()
        assert [r["variant"] for r in table] == list(range(6))
        assert table[0][NOMINAL_ROUTE] == pytest.approx(table[0]["expected_detections"])
        figure = client.get(f"/v1/batches/{batch_id}/figure")
        assert figure.headers["content-type"] == "image/png" and figure.content[:4] == b"\x89PNG"
        # Refused, naming the field; unknown fields too.
        bad = client.post("/v1/batches", headers=AUTH, json={
            "scenario": load_scenario("fig7").model_dump(mode="json"),
            "variations": {"count": 2, "speed_max_km_s": [0.01, 0.2]},
        })  # fmt: skip
        assert bad.status_code == 422 and "speed_max_km_s: got low 0.01" in bad.text
        extra = client.post("/v1/batches", headers=AUTH, json={
            "scenario": load_scenario("fig7").model_dump(mode="json"),
            "variations": {"count": 2, "colour": "red"},
        })  # fmt: skip
        assert extra.status_code == 422 and "colour" in extra.text
        # Cancelled while it runs: it stops after the variants in flight.
        long_id = _post(client, 400)
        poll_status(client, f"/v1/batches/{long_id}", {"running", *FINAL}, 60)
        assert client.delete(f"/v1/batches/{long_id}", headers=AUTH).status_code == 200
        cancelled = poll_status(client, f"/v1/batches/{long_id}", FINAL, 60)
        assert cancelled["status"] == "cancelled" and cancelled["progress"]["done"] < 400
        assert client.get(f"/v1/batches/{long_id}/table").status_code == 409


def test_a_batch_interrupted_by_kill_9_resumes_with_the_variants_it_had(tmp_path: Path) -> None:
    mark = str(time.monotonic_ns())
    with served(tmp_path, LOWOBS_TEST_RUN=mark) as client:
        batch_id = _post(client, 40)
        deadline = time.monotonic() + 120
        while client.get(f"/v1/batches/{batch_id}").json()["progress"].get("done", 0) < 6:
            assert time.monotonic() < deadline
            time.sleep(0.2)
        os.kill(int(client.headers["X-Test-Pid"]), signal.SIGKILL)
    # Its batch workers end with it (orphaned, they had waited for ever).
    deadline = time.monotonic() + 10
    while _processes_marked(f"LOWOBS_TEST_RUN={mark}") and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _processes_marked(f"LOWOBS_TEST_RUN={mark}") == []
    with sqlite3.connect(tmp_path / "lowobs.sqlite3") as db:
        (kept,) = db.execute(
            "SELECT COUNT(*) FROM batch_rows WHERE batch_id = ?", (batch_id,)
        ).fetchone()
    assert 6 <= kept < 40
    with served(tmp_path) as client:
        batch = poll_status(client, f"/v1/batches/{batch_id}", FINAL, 240)
        assert batch["status"] == "succeeded" and batch["summary"]["variants"] == 40
    log = "".join(p.read_text() for p in tmp_path.glob("serve-*.log"))
    started = [json.loads(line) for line in log.splitlines()
               if line.startswith("{") and '"batch started"' in line]  # fmt: skip
    # By time: the two servers' logs are read in no particular order (their names are ports).
    started.sort(key=lambda entry: float(entry["ts"]))
    assert [s["to_plan"] for s in started] == [40, 40 - kept]


def _processes_marked(mark: str) -> list[int]:
    """The live processes whose environment holds ``mark`` (a run's children inherit it)."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and mark.encode() in (entry / "environ").read_bytes():
                found.append(int(entry.name))
        except OSError:
            continue
    return found


def test_lowobs_batch_writes_its_table_summary_and_figure(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "service.cli", "batch", "fig7", "--count", "4", "--seed", "1",
         "--radar-sigma-km", "3", "--workers", "2", "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "4 of 4 planned" in done.stdout and "plans/min" in done.stdout
    assert "batch of fig7" in done.stderr  # the progress bar
    summary = json.loads((tmp_path / "out/summary.json").read_text())
    assert summary["variants"] == 4 and summary["wall_time_s"] > 0
    assert pq.read_table(tmp_path / "out/table.parquet").num_rows == 4
    assert (tmp_path / "out/study.png").read_bytes()[:4] == b"\x89PNG"
