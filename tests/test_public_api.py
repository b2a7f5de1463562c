"""The planner as a library: the README's example, trajectories you can evaluate, plan documents."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

import planner
from planner import LegTrajectory, MissionPlan, PlanDocument
from planner.track import TrackSamples

ROOT = Path(__file__).resolve().parents[1]
BEFORE_PLAN_DOCUMENT = Path(__file__).parent / "data" / "plan_fig8_before_plan_document.json"


def test_the_readme_example_plans_fig9_in_three_lines() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"<!-- example: public-api -->\s*```python\n(.*?)```", readme, re.S)
    assert block is not None, "README lost its public-API example"
    code = block.group(1)
    assert len([line for line in code.splitlines() if line.strip()]) == 3
    namespace: dict[str, object] = {}
    exec(compile(code, "README.md", "exec"), namespace)
    mission = namespace["mission"]
    assert isinstance(mission, MissionPlan) and mission.scenario.name.startswith("fig9")
    # The paper's six legs, then the way from T3 (inside a zone) to a loiter clear of it.
    assert mission.succeeded and len(mission.legs) == 7


def test_the_public_names_are_the_documented_ones() -> None:
    assert sorted(planner.__all__) == sorted(
        ["Scenario", "load_scenario", "plan", "MissionPlan", "PlanDocument", "LegTrajectory",
         "score_track"]
    )  # fmt: skip
    for name in planner.__all__:
        assert getattr(planner, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = planner.nope


@pytest.mark.parametrize("name", ["fig7_plan", "fig9_plan"])
def test_trajectory_eval_agrees_with_the_samples_and_its_own_derivative(
    name: str, request: pytest.FixtureRequest
) -> None:
    plan: MissionPlan = request.getfixturevalue(name)
    for leg in plan.legs:
        trajectory, samples = leg.trajectory, leg.samples
        assert trajectory.start_time_s == pytest.approx(samples.t_s[0], abs=1e-9)
        assert trajectory.end_time_s == pytest.approx(samples.t_s[-1], abs=1e-6)
        state = trajectory.eval(samples.t_s)
        # 1 m against the 1 s samples the plan reports (and the evaluator scored).
        gap_km = np.hypot(state.north_km - samples.north_km, state.east_km - samples.east_km)
        assert gap_km.max() < 1e-3, (leg.index, leg.status, gap_km.max())
        # Velocity against central differences of position at arbitrary times (h = 1 ms).
        t = np.linspace(trajectory.start_time_s + 1, trajectory.end_time_s - 1, 97)
        h = 1e-3
        ahead, behind = trajectory.position_km(t + h), trajectory.position_km(t - h)
        fd = (ahead - behind) / (2 * h)
        v = trajectory.eval(t)
        np.testing.assert_allclose(v.velocity_north_km_s, fd[:, 0], atol=1e-8)
        np.testing.assert_allclose(v.velocity_east_km_s, fd[:, 1], atol=1e-8)
        # Speed and heading derive from the velocity; curvature from finite differences of
        # heading along the path.
        np.testing.assert_allclose(v.speed_km_s, np.hypot(fd[:, 0], fd[:, 1]), atol=1e-8)
        turned = trajectory.eval(t + h).heading_rad - trajectory.eval(t - h).heading_rad
        dpsi = np.angle(np.exp(1j * turned)) / (2 * h)
        np.testing.assert_allclose(v.curvature_per_km, dpsi / v.speed_km_s, atol=1e-5)


def test_trajectory_refuses_times_outside_its_leg(fig7_plan: MissionPlan) -> None:
    trajectory = fig7_plan.legs[0].trajectory
    with pytest.raises(ValueError, match=r"t_s: got times in \[-5"):
        trajectory.eval(-5.0)
    with pytest.raises(ValueError, match="coefficients: got shape"):
        LegTrajectory(trajectory.knots, trajectory.order, trajectory.coefficients[1:], 10.0)


def test_a_plan_document_round_trips_through_json(fig9_plan: MissionPlan) -> None:
    document = PlanDocument.model_validate_json(fig9_plan.to_document().model_dump_json())
    assert document.succeeded and document.statuses == [leg.status for leg in fig9_plan.legs]
    for written, leg in zip(document.legs, fig9_plan.legs, strict=True):
        t = leg.samples.t_s
        np.testing.assert_allclose(
            written.leg_trajectory().position_km(t), leg.trajectory.position_km(t), atol=1e-12
        )
    np.testing.assert_allclose(document.track().east_km, fig9_plan.samples.east_km, atol=1e-12)
    assert document.metrics == fig9_plan.metrics


def test_a_plan_written_before_plan_documents_still_loads() -> None:
    raw = json.loads(BEFORE_PLAN_DOCUMENT.read_text(encoding="utf-8"))
    assert "trajectory" not in raw["legs"][0]  # written by the planner as of a8b61c9
    document = PlanDocument.model_validate(raw)
    leg = document.legs[0]
    samples: TrackSamples = leg.track()
    trajectory = leg.leg_trajectory()  # a spline through the samples
    state = trajectory.eval(samples.t_s)
    assert np.hypot(state.north_km - samples.north_km, state.east_km - samples.east_km).max() < 1e-9
    np.testing.assert_allclose(state.speed_km_s[1:-1], samples.speed_km_s[1:-1], rtol=1e-3)


def test_a_plan_document_names_what_is_wrong() -> None:
    raw = json.loads(BEFORE_PLAN_DOCUMENT.read_text(encoding="utf-8"))
    raw["legs"][0]["samples"]["t_s"] = raw["legs"][0]["samples"]["t_s"][:-1]
    with pytest.raises(ValueError, match="samples: got lengths"):
        PlanDocument.model_validate(raw)
    raw = json.loads(BEFORE_PLAN_DOCUMENT.read_text(encoding="utf-8"))
    raw["legs"][0]["colour"] = "red"
    with pytest.raises(ValueError, match="colour"):
        PlanDocument.model_validate(raw)
