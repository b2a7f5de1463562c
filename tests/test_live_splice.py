"""A live mission: the mock flies fig9, a radar pops up, the remainder is re-planned and spliced.

Over real sockets: ``service.live.fly`` uploads and starts the plan, follows the mock's telemetry,
applies the timed update once the vehicle's plan time reaches it, and splices the re-planned
remainder into the mission on the vehicle (uploaded, read back, current item set again as
ArduPilot needs). The flown track is then scored on the tables.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from planner.document import PlanDocument
from planner.evaluation import score_track
from planner.handover import distance_from_plan_in_force_m, point_beside
from planner.limits import limit_margins, stretch_margins
from planner.mission import MissionPlan, plan_mission
from planner.scenario import load_scenario
from service.cli import main
from service.live.fly import FlightReport, UpdateSchedule, fly
from service.live.records import HandoverLead, ReplanRecord
from service.mavlink.upload import UploadRequest
from sitl_mock.vehicle import MockVehicle, VehicleConfig
from tests.conftest import free_udp_port

TIME_SCALE = 40.0
#: The handover 400 mission seconds after the update (the lead's floor; the adaptive part, the
#: measured re-plan time at the vehicle's pace, is under it here: 10 s of wall time at 40x, where
#: a 2x slower hour of this machine took 5-6 s to verify). Seen with the adaptive lead alone: the
#: pace read early in the flight put the handover 100 s early, or a slow re-plan came "late".
LEAD_S = 400.0
#: The radar pops up at 500 s, so that the handover falls at about 900 s: after T1 (843 s), which
#: lies in the new radar's zone and must be flown to either way. Earlier, the exposure around T1 is
#: the same with or without the re-plan (seen: 154 against 185 from 772 s).
POPUP_AT_S = 500.0


def _fly_on_the_mock(
    plan: PlanDocument, schedule: UpdateSchedule, until_s: float, lead_s: float = LEAD_S
) -> FlightReport:
    """Fly ``plan`` on a mock ArduPilot at :data:`TIME_SCALE` over UDP, applying ``schedule``.

    ``lead_s`` is the handover lead's floor (mission s).
    """
    port = free_udp_port()
    config = VehicleConfig(autopilot="ardupilot", time_scale=TIME_SCALE)
    with MockVehicle(f"udpin:127.0.0.1:{port}", config):
        return fly(
            plan, UploadRequest(f"udpout:127.0.0.1:{port}"), schedule, until_s=until_s,
            lead=HandoverLead(floor_s=lead_s),
        )  # fmt: skip


def _popup_schedule(plan: PlanDocument) -> UpdateSchedule:
    """R4 appears at :data:`POPUP_AT_S`, 12 km left of ``plan``'s track at 1150 s."""
    north, east = point_beside(plan, 1150.0, -12.0)
    return UpdateSchedule.model_validate(
        {"updates": [{"at_s": POPUP_AT_S, "id": "popup", "update": {
            "add_radars": [{"name": "R4", "north_km": north, "east_km": east}]}}]}
    )  # fmt: skip


def test_a_popup_radar_is_avoided_by_the_flown_track_after_the_splice(
    fig9_plan: MissionPlan,
) -> None:
    plan = fig9_plan.to_document()
    schedule = _popup_schedule(plan)
    report = _fly_on_the_mock(plan, schedule, until_s=1350.0)
    [record] = report.records
    assert record.outcome == "spliced", record.line()
    # Before it, the rehearsal timed every step of a pop-up's re-plan (a radar of its own
    # beside the plan, solved and converted, the mission read back) and sent nothing: the
    # vehicle flew the plan it took off with until the handover (within 200 m of its path).
    rehearsal = report.rehearsal
    assert rehearsal is not None and rehearsal.plan_time_s is not None
    assert set(rehearsal.timings_s) == {"predict", "solve", "convert", "upload", "verify"}, (
        rehearsal.line()
    )
    assert rehearsal.plan_time_s < POPUP_AT_S and "nothing uploaded" in rehearsal.reason
    assert report.track is not None and record.handover_time_s is not None
    before = report.track.between(0.0, record.handover_time_s)
    off_m = distance_from_plan_in_force_m(before, plan, plan, record.handover_time_s)
    assert off_m.max() < 200.0, off_m.max()
    assert record.handover_time_s is not None and record.plan_time_s is not None
    assert POPUP_AT_S <= record.plan_time_s < POPUP_AT_S + 20.0
    assert 843.0 < record.handover_time_s < 1050.0, record.handover_time_s  # after T1
    assert set(record.timings_s) == {"predict", "solve", "convert", "upload", "verify", "handover"}
    assert report.track is not None
    flown = report.track.between(record.handover_time_s, 1350.0)
    # Around the splice and after it the vehicle keeps to the plan in force (the old one up to
    # the handover, the new one after it), within 200 m: measured against the path, not against
    # the new plan from the handover's time on (a vehicle 1 s behind the plan's clock is 250 m
    # short of the handover point then: seen 220 m in CI).
    around = report.track.between(record.handover_time_s - 120.0, 1350.0)
    away_m = distance_from_plan_in_force_m(around, plan, report.plan, record.handover_time_s)
    assert away_m.max() < 200.0, away_m.max()
    # Through the splice (10 s before the handover to 120 s after it) the aircraft turns no
    # tighter than the autopilot's own L1 tracking of the plan's waypoints does elsewhere in
    # the same flight (T1's turn, 60 s before the handover, included), to 3 %: on the 0.5 s
    # track the mock turns at 0.84-0.85 of the minimum radius for a moment at many waypoints
    # (ArduPlane SITL flies its arcs at 0.87-0.90, README). Measured in three flights: 0.94-1.29
    # at the splice against 0.84-0.86 elsewhere. A kink at the splice flew 0.62-0.67 before the
    # causes README lists were mended. (The old window, from 60 s before the handover, held
    # T1's turn, the autopilot's and not the splice's: 0.837-0.849, against a bound of 0.83.)
    vehicle = plan.scenario.vehicle
    window = (record.handover_time_s - 10.0, record.handover_time_s + 120.0)
    splice = stretch_margins(report.track, vehicle, *window)
    elsewhere = min(
        stretch_margins(report.track, vehicle, *stretch).turn_radius_ratio
        for stretch in ((0.0, window[0]), (window[1], 1350.0))
    )
    assert splice.turn_radius_ratio >= 0.97 * elsewhere, (splice, elsewhere)
    # Its exposure to the new radar, scored on the tables from the flown track, against the
    # plan in force's over the same mission time.
    scenario = report.plan.scenario
    k = [r.name for r in scenario.radars].index("R4")
    end = float(flown.t_s[-1])
    kept = plan.track().between(record.handover_time_s, end)
    flown_exposure = score_track(flown, scenario).radars[k].expected_detections
    old_exposure = score_track(kept, scenario).radars[k].expected_detections
    assert flown_exposure <= 0.3 * old_exposure, (
        flown_exposure, old_exposure, record.line(), record.starts
    )  # fmt: skip
    # The record says which start each re-planned leg was solved from, and what each found.
    assert {int(line.split()[1]) for line in record.starts} == set(record.replanned_legs)
    print(
        f"{record.line()}; R4 exposure flown {flown_exposure:.1f} against {old_exposure:.1f} "
        f"without the re-plan; at most {away_m.max():.0f} m from the plan in force (at "
        f"{around.t_s[int(np.argmax(away_m))]:.0f} s); tightest turn at the splice "
        f"{splice.turn_radius_ratio:.3f} of the minimum radius, elsewhere {elsewhere:.3f}"
    )


#: The planning margin for the autopilot's tracking the README measures (bench_live.py
#: --plan-radius-factor 1.15, 10 flights: at least 1.035 of the airframe's radius at the splices
#: and 1.080 anywhere on 1 s samples; x 1.10 held all but the splice below, 0.926).
TRACKING_MARGIN = 1.15


def test_a_plan_with_a_tracking_margin_is_flown_within_the_airframes_turn_radius() -> None:
    """fig9 planned at 1.15x the minimum radius: the flown 1 s turns, splice included, keep 98 %.

    The hardest splice of the live bench: R4 pops up at 780 s 12 km left of the track at 1100 s
    and the handover (899-908 s) lies inside its zone, so the re-plan turns away at its
    tightest at once, from a wide arc. The aircraft rolls into that turn late and then turns
    tighter than planned to catch up: 1.15 of the airframe's radius planned, 1.05-1.09 flown;
    at x 1.10, 0.93-0.94 flown. Judged against the airframe's 5 km radius: issue 14's limit at
    the splice on 1 s samples, with the 2 % of the limits' check.
    """
    airframe = load_scenario("fig9")
    vehicle = airframe.vehicle
    plan = plan_mission(airframe.with_turn_radius_margin(TRACKING_MARGIN)).to_document()
    north, east = point_beside(plan, 1100.0, -12.0)
    schedule = UpdateSchedule.model_validate(
        {"updates": [{"at_s": 780.0, "id": "popup", "update": {
            "add_radars": [{"name": "R4", "north_km": north, "east_km": east}]}}]}
    )  # fmt: skip
    report = _fly_on_the_mock(plan, schedule, until_s=1350.0, lead_s=118.0)
    [record] = report.records
    assert record.outcome == "spliced", record.line()
    assert report.track is not None and record.handover_time_s is not None
    handover = record.handover_time_s
    radar = next(r for r in report.plan.scenario.radars if r.name == "R4")
    at_handover = report.plan.track().between(handover, handover)
    inside_km = radar.engagement_radius_km - float(
        np.hypot(at_handover.north_km[0] - north, at_handover.east_km[0] - east)
    )
    assert inside_km > 0.0, (handover, inside_km)  # the case that turns away at once
    # One set of 1 s samples for both, so a turn reads the same in the window as in the flight
    # (planner.limits.stretch_margins).
    flight = report.track.between(0.0, 1350.0).resampled(1.0)
    at_splice = stretch_margins(flight, vehicle, handover - 60.0, handover + 120.0)
    anywhere = limit_margins(flight, vehicle).turn_radius_ratio
    assert at_splice.turn_radius_ratio >= 0.98 and anywhere >= 0.98, (
        at_splice, anywhere, record.line(),
    )  # fmt: skip
    print(
        f"handover {handover:.1f} s, {inside_km:.1f} km inside R4's zone; 1 s turns at the splice "
        f"{at_splice.turn_radius_ratio:.3f}, anywhere {anywhere:.3f} of the airframe's"
    )


def test_the_first_lead_is_the_guess_or_the_rehearsal_whichever_is_longer() -> None:
    """Until a re-plan is measured: a rehearsal longer than the guess lengthens the lead, a
    shorter one does not shorten it (one sample); measured re-plans, late ones too, then rule."""
    pace = 40.0
    assert HandoverLead().mission_s(pace) == pytest.approx(1.5 * 2.0 * pace)
    assert HandoverLead(rehearsed_s=5.0).mission_s(pace) == pytest.approx(1.5 * 5.0 * pace)
    assert HandoverLead(rehearsed_s=1.0).mission_s(pace) == pytest.approx(1.5 * 2.0 * pace)
    lead = HandoverLead(rehearsed_s=5.0, measured_s=[1.0, 2.0])
    assert lead.mission_s(pace) == pytest.approx(1.5 * 2.0 * pace)
    assert HandoverLead(rehearsed_s=5.0).mission_s(1.0) == 30.0  # the floor


def test_the_lead_learns_a_replans_own_steps_not_what_it_waited_for() -> None:
    """A wait in the queue and a late first try ran before the try placed its handover."""
    record = ReplanRecord(
        "u", "spliced", "", timings_s={"queued": 5.0, "late try": 3.0, "solve": 1.0, "verify": 0.5}
    )
    assert record.total_s == pytest.approx(9.5)  # the update's POST to verified
    assert record.own_s == pytest.approx(1.5)  # what the next lead must cover


def test_a_radar_removed_and_a_waypoint_moved_ahead_are_flown(fig9_plan: MissionPlan) -> None:
    """Two updates in one flight: R2 (guarding T2) destroyed at 1000 s, W3 moved at 1450 s.

    Without R2 the leg to T2 flies straighter: the vehicle reaches T2 earlier than the plan it
    took off with (measured on its own clock). W3 moved 15 km and 15 km: the flown track passes
    it within the plan's final radius.
    """
    plan = fig9_plan.to_document()
    moved_w3 = (185.0, -55.0)
    schedule = UpdateSchedule.model_validate({"updates": [
        {"at_s": 1000.0, "id": "no-R2", "update": {"remove_radars": ["R2"]}},
        {"at_s": 1450.0, "id": "W3", "update": {"move_waypoints": [
            {"name": "W3", "north_km": moved_w3[0], "east_km": moved_w3[1]}]}},
    ]})  # fmt: skip
    report = _fly_on_the_mock(plan, schedule, until_s=2150.0)
    removed, moved = report.records
    assert removed.outcome == "spliced" and moved.outcome == "spliced", (
        removed.line(), moved.line(),
    )  # fmt: skip
    assert removed.remainder_cost is not None and removed.old_remainder_cost is not None
    assert removed.remainder_cost < removed.old_remainder_cost
    assert report.track is not None
    track = report.track
    # T2 reached earlier than planned at take-off (1795 s).
    t2 = next(p for p in plan.scenario.route if p.name == "T2")
    d_t2 = np.hypot(track.north_km - t2.north_km, track.east_km - t2.east_km)
    planned_t2_s = float(plan.legs[3].samples.t_s[-1])
    flown_t2_s = float(track.t_s[int(np.argmin(d_t2))])
    assert d_t2.min() < 0.5 and flown_t2_s < planned_t2_s - 20.0, (flown_t2_s, planned_t2_s)
    # The moved W3 is reached.
    reach_km = plan.scenario.solver.final_radius_km
    d_w3 = np.hypot(track.north_km - moved_w3[0], track.east_km - moved_w3[1])
    assert d_w3.min() <= reach_km + 0.1, (d_w3.min(), reach_km)
    print(
        f"{removed.line()}\n{moved.line()}\nT2 flown at {flown_t2_s:.0f} s against "
        f"{planned_t2_s:.0f} s planned before; W3 passed at {d_w3.min() * 1000:.0f} m"
    )


def test_fly_names_the_field_of_a_bad_updates_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    updates = tmp_path / "updates.json"
    updates.write_text(json.dumps({"updates": [{"at_s": -5, "update": {"remove_radars": ["R1"]}}]}))
    code = main(["fly", "fig9", "--connection", "udpout:127.0.0.1:9", "--updates", str(updates)])
    assert code == 2
    assert "updates.0.at_s" in capsys.readouterr().err
