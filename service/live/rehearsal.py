"""The rehearsal's pop-up radar: the update a live mission times before a real one comes.

:meth:`service.live.mission.LiveMission.rehearse` prepares this update as it would a real one
(:func:`service.live.preparation.prepare`) and sends nothing: its wall time is the handover
lead's first measured figure (:class:`service.live.records.HandoverLead`).
"""

from __future__ import annotations

from planner.document import PlanDocument
from planner.handover import point_beside
from planner.updates import MissionUpdate

#: The rehearsal's radar: this far to the left of the plan, and this long after the handover:
#: the issue's pop-up (12 km beside the track ahead), about the middle of bench_live's cases
#: (R4 beside the track 144-330 s after their handovers).
REHEARSAL_SIDE_KM = 12.0
REHEARSAL_AHEAD_S = 250.0


def rehearsal_update(plan: PlanDocument, handover_s: float) -> MissionUpdate | None:
    """Return a pop-up radar beside ``plan`` :data:`REHEARSAL_AHEAD_S` after ``handover_s``.

    Named ``rehearsal<k>`` with the first ``k`` no radar of the plan holds; None where the plan
    ends before that point.
    """
    beside_s = handover_s + REHEARSAL_AHEAD_S
    if beside_s >= float(plan.legs[-1].track().t_s[-1]):
        return None
    north, east = point_beside(plan, beside_s, -REHEARSAL_SIDE_KM)
    names = {r.name for r in plan.scenario.radars}
    name = next(f"rehearsal{k}" for k in range(len(names) + 1) if f"rehearsal{k}" not in names)
    return MissionUpdate.model_validate(
        {"add_radars": [{"name": name, "north_km": north, "east_km": east}]}
    )
