"""A live mission on the real autopilot: a pop-up radar re-planned and spliced on ArduPlane SITL.

ArduPlane takes off and flies the ``sitl`` mission (scaled to its plane); just after W1 a radar
appears 0.4 km beside the planned track ahead. The re-planned remainder is spliced into the
mission the plane flies, with the current item set again as ArduPilot needs. The flown track
(ArduPlane's own positions, scored on the tables) keeps out of the new radar's zone, and the
plane never leaves AUTO, never goes back an item, and never strays 200 m from the plan in force.
The module's own SITL (conftest's ``arduplane_sitl``; skipped where ArduPlane is absent): the
plane starts on the ground at its home.
"""

from __future__ import annotations

import itertools

import numpy as np

from planner.evaluation import score_track
from planner.handover import distance_from_plan_in_force_m, point_beside
from planner.mission import MissionPlan
from planner.scenario import Radar
from service.live.fly import UpdateSchedule, fly
from service.live.records import HandoverLead
from service.mavlink.upload import UploadRequest
from service.mavlink.vehicle_state import VehicleState
from tests.conftest import ArduPlaneSitl

#: Leg 2 (W1 to T) runs from 233 s to 477 s of the plan; the update comes 17 s after W1 and
#: the radar sits beside the track at 380 s, 0.4 km to its right: the plan passes inside its
#: 0.6 km zone.
POPUP_AT_S = 250.0
BESIDE_S = 380.0
RIGHT_KM = 0.4
#: At speedup 10 the first guess (3 s of wall time, x1.5) is 45 mission seconds anyway.
LEAD_FLOOR_S = 40.0


def test_arduplane_flies_around_a_popup_radar_spliced_in_flight(
    arduplane_sitl: ArduPlaneSitl, sitl_plan: MissionPlan
) -> None:
    plan = sitl_plan.to_document()
    north, east = point_beside(plan, BESIDE_S, RIGHT_KM)
    r3 = Radar(name="R3", north_km=north, east_km=east, engagement_radius_km=0.6)
    popup = {"add_radars": [r3.model_dump()]}
    schedule = UpdateSchedule.model_validate(
        {"updates": [{"at_s": POPUP_AT_S, "id": "popup", "update": popup}]}
    )
    heard: list[tuple[float, str | None, int | None]] = []

    def on_state(state: VehicleState, plan_time_s: float | None) -> None:
        if plan_time_s is not None:
            heard.append((plan_time_s, state.mode, state.current_seq))

    report = fly(
        plan, UploadRequest(arduplane_sitl.connection, tolerance_m=30.0, arm=True), schedule,
        lead=HandoverLead(floor_s=LEAD_FLOOR_S), on_state=on_state,
    )  # fmt: skip
    [record] = report.records
    assert record.outcome == "spliced", record.line()
    assert record.handover_time_s is not None and POPUP_AT_S < record.handover_time_s < BESIDE_S
    handover_s = record.handover_time_s
    print(record.line())

    # AUTO from the first position to the loiter, the items only ever forward.
    modes = {mode for _, mode, _ in heard}
    assert modes == {"AUTO"}, modes
    seqs = [seq for _, _, seq in heard if seq is not None]
    assert all(b >= a for a, b in itertools.pairwise(seqs)), seqs
    assert seqs[-1] == len(report.items) - 1  # it reached the final loiter

    # The flown track keeps out of R3's zone; the plan without the re-plan would not have.
    assert report.track is not None
    with_r3 = plan.scenario.model_copy(update={"radars": [*plan.scenario.radars, r3]})
    end_s = float(report.track.t_s[-1])
    flown = score_track(report.track.between(handover_s, end_s), with_r3).radars[-1]
    kept = score_track(plan.track().between(handover_s, end_s), with_r3).radars[-1]
    assert kept.time_in_zone_s > 10.0, kept
    assert flown.time_in_zone_s == 0.0, flown
    assert flown.expected_detections <= 0.2 * kept.expected_detections, (flown, kept)

    # Never more than 200 m from the plan in force: the old plan before the handover, the new
    # one after it (from the base on: the take-off and the climb out to the base come before).
    on_route = report.track.between(0.0, end_s)
    away_m = distance_from_plan_in_force_m(on_route, plan, report.plan, handover_s)
    assert float(away_m.max()) <= 200.0, float(away_m.max())
    # No stop and no circle at the splice: flying on at speed, turning less than a full turn.
    around = report.track.between(handover_s - 30.0, handover_s + 60.0)
    heading = np.unwrap(np.arctan2(around.velocity_east_km_s, around.velocity_north_km_s))
    assert float(np.ptp(heading)) < 1.5 * np.pi, np.degrees(np.ptp(heading))
    assert float(around.speed_km_s.min()) > 0.6 * plan.scenario.vehicle.speed_min_km_s
    print(
        f"R3 flown {flown.expected_detections:.2f} against {kept.expected_detections:.2f} kept "
        f"({flown.time_in_zone_s:.0f} s against {kept.time_in_zone_s:.0f} s in its zone); "
        f"at most {away_m.max():.0f} m from the plan in force (at "
        f"{on_route.t_s[int(np.argmax(away_m))]:.0f} s; the handover at {handover_s:.0f} s)"
    )
