"""Scenario documents: built-ins, defaults, and errors that name the field."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError

from planner.scenario import BUILTIN_SCENARIOS, Scenario, load_scenario

MINIMAL: dict[str, Any] = {
    "origin": {"lat_deg": 35.0, "lon_deg": -117.0},
    "vehicle": {
        "altitude_km": 12.0,
        "speed_min_km_s": 0.1,
        "speed_max_km_s": 0.2,
        "min_turn_radius_km": 4.0,
    },
    "radars": [{"north_km": 0.0, "east_km": 0.0}],
    "route": [{"north_km": -10.0, "east_km": 0.0}, {"north_km": 10.0, "east_km": 5.0}],
}


def test_builtin_scenarios_match_the_paper() -> None:
    for name in BUILTIN_SCENARIOS:
        assert load_scenario(name).name == name
    fig9 = load_scenario("fig9")
    assert [(p.north_km, p.east_km) for p in fig9.route] == [
        (-100, -100), (-46, -30), (0, 30), (100, 25), (200, 20), (200, -40), (200, -130),
    ]  # fmt: skip
    assert [(r.north_km, r.east_km) for r in fig9.radars] == [(0, 0), (200, 50), (200, -100)]
    assert all(r.engagement_radius_km == 40.0 for r in fig9.radars)


def test_minimal_document_gets_documented_defaults() -> None:
    scenario = Scenario.model_validate(MINIMAL)
    assert scenario.radars[0].engagement_radius_km == 40.0
    assert scenario.radars[0].scan_period_s == 10.0
    assert scenario.objective.kind == "risk"
    assert scenario.vehicle.initial_heading_deg is None


@pytest.mark.parametrize(
    ("patch", "field", "fragment"),
    [
        ({"colour": "red"}, "colour", "Extra inputs are not permitted"),
        ({"vehicle": {**MINIMAL["vehicle"], "wings": 2}}, "vehicle.wings", "Extra inputs"),
        ({"radars": [{"north_km": 0.0}]}, "radars.0.east_km", "Field required"),
        ({"route": [{"north_km": 0.0, "east_km": 0.0}]}, "route", "at least 2"),
        (
            {"vehicle": {**MINIMAL["vehicle"], "speed_min_km_s": 0.3}},
            "vehicle",
            "speed_min_km_s: got 0.3",
        ),
        ({"guidance": "magic"}, "", "guidance: got 'magic'"),
        ({"solver": {"order": 4, "smoothness": 4}}, "solver", "solver.smoothness: got 4"),
        (
            {"objective": {"kind": "paper", "time_weight": 1.0, "pnd_weight": 2.0}},
            "",
            "objective.pnd_weight: got 2.0",
        ),
        (
            {"route": [{"north_km": 1.0, "east_km": 1.0}, {"north_km": 1.0, "east_km": 1.0}]},
            "",
            "route[1]: got the same point",
        ),
    ],
)
def test_invalid_documents_name_the_field(patch: dict[str, Any], field: str, fragment: str) -> None:
    with pytest.raises(ValidationError) as info:
        Scenario.model_validate({**MINIMAL, **patch})
    text = str(info.value)
    assert fragment in text
    if field:
        assert field in text


def test_load_scenario_from_path_and_errors(tmp_path: Path) -> None:
    path = tmp_path / "s.json"
    path.write_text(json.dumps(MINIMAL))
    assert load_scenario(path).route[1].east_km == 5.0
    with pytest.raises(FileNotFoundError, match="expected a built-in name"):
        load_scenario(tmp_path / "missing.json")


def test_a_turn_radius_margin_widens_the_planned_turns_only() -> None:
    """x 1.15 on a 4 km radius plans 4.6 km turns; the rest of the mission and its own vehicle
    stay as they were, and a factor that makes the radius invalid names the field."""
    airframe = Scenario.model_validate(MINIMAL)
    planned = airframe.with_turn_radius_margin(1.15)
    assert planned.vehicle.min_turn_radius_km == pytest.approx(4.6, rel=1e-12)
    assert airframe.vehicle.min_turn_radius_km == 4.0
    assert planned.vehicle.speed_max_km_s == airframe.vehicle.speed_max_km_s
    assert planned.route == airframe.route and planned.radars == airframe.radars
    with pytest.raises(ValidationError, match="min_turn_radius_km"):
        airframe.with_turn_radius_margin(0.0)
