"""lowobs' planner: low-observable trajectories after Inanc et al., as a Python library.

>>> from planner import plan, load_scenario
>>> mission = plan(load_scenario("fig9"))
>>> mission.legs[0].trajectory.eval(100.0).speed_km_s

The names below load on first use, so importing one light module (``planner.scenario``) does not
build the NLP stack.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from planner.document import PlanDocument as PlanDocument
    from planner.evaluation import score_track as score_track
    from planner.mission import MissionPlan as MissionPlan
    from planner.mission import plan_mission as plan
    from planner.scenario import Scenario as Scenario
    from planner.scenario import load_scenario as load_scenario
    from planner.trajectory import LegTrajectory as LegTrajectory

#: Public name -> (module, attribute).
_EXPORTS = {
    "Scenario": ("planner.scenario", "Scenario"),
    "load_scenario": ("planner.scenario", "load_scenario"),
    "plan": ("planner.mission", "plan_mission"),
    "MissionPlan": ("planner.mission", "MissionPlan"),
    "PlanDocument": ("planner.document", "PlanDocument"),
    "LegTrajectory": ("planner.trajectory", "LegTrajectory"),
    "score_track": ("planner.evaluation", "score_track"),
}
__all__ = [
    "LegTrajectory", "MissionPlan", "PlanDocument", "Scenario", "load_scenario", "plan",
    "score_track",
]  # fmt: skip


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'planner' has no attribute {name!r}")
    module, attribute = _EXPORTS[name]
    return getattr(importlib.import_module(module), attribute)
