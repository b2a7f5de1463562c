"""`lowobs plan`: the plan JSON document and the figure."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from planner.mission import MissionPlan
from service.cli import main
from service.cli.planning import summary_line


def test_plan_writes_json_and_figure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, png = tmp_path / "plan.json", tmp_path / "fig8.png"
    assert main(["plan", "fig8", "--json", str(out), "--plot", str(png)]) == 0
    assert "mission:" in capsys.readouterr().out
    plan = json.loads(out.read_text())
    assert set(plan) >= {"legs", "metrics", "straight_line_metrics", "scenario"}
    previous_end_s = 0.0
    for leg in plan["legs"]:
        assert set(leg) >= {
            "status", "ipopt_status", "iterations", "solve_time_s", "final_time_s", "samples",
            "metrics",
        }  # fmt: skip
        samples = leg["samples"]
        assert set(samples) == {"t_s", "north_km", "east_km", "speed_km_s", "heading_rad"}
        t = np.array(samples["t_s"])
        # Each leg starts when the one before ended (fig8: its leg, then the way to the loiter).
        assert t[0] == pytest.approx(previous_end_s) and np.all(np.diff(t) > 0)
        assert np.max(np.diff(t)) <= 1.0 + 1e-9
        assert t[-1] - t[0] == pytest.approx(leg["final_time_s"])
        previous_end_s = t[-1]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plan_rejects_a_missing_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "no-such-scenario.json"]) == 2
    assert "expected a built-in name" in capsys.readouterr().err


def test_the_summary_leads_with_the_gain_and_names_a_saturated_p_detect(
    fig9_plan: MissionPlan,
) -> None:
    line = summary_line(fig9_plan.metrics, fig9_plan.straight_line_metrics)
    expected = f"mission: expected detecting scans {fig9_plan.metrics.expected_detections:.3g}"
    assert line.startswith(expected), line
    straight = fig9_plan.straight_line_metrics.expected_detections
    assert f"against {straight:.3g}" in line and "both saturate at 1" in line
    assert fig9_plan.metrics.expected_detections < 0.5 * straight


def test_a_plan_exports_as_a_picture(
    fig8_plan: MissionPlan, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plan_json, png = tmp_path / "fig8.json", tmp_path / "fig8.png"
    plan_json.write_text(fig8_plan.to_document().model_dump_json())
    assert main(["mission", "export", str(plan_json), "--format", "png", "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["mission", "export", str(plan_json), "--format", "png"]) == 2
    assert "needs -o" in capsys.readouterr().err
