"""Live missions when things go wrong: a 20 % lossy radio, a vehicle silent in mid-splice, a late
re-plan.

Real sockets throughout: the mock flies fig9 behind :class:`sitl_mock.lossy_link.LossyRelay`, a
UDP relay that drops, duplicates and reorders datagrams (seeded). In each case the vehicle ends
up holding a valid mission, read back over the link and compared item by item with the one the
live mission says is in force, and the re-plan's record says what happened.
"""

from __future__ import annotations

import threading
import time

from planner.handover import point_beside
from planner.mission import MissionPlan
from planner.updates import MissionUpdate
from service.live.fly import UpdateSchedule, fly
from service.live.mission import LiveMission
from service.live.records import HandoverLead
from service.mavlink.conversion import ConversionOptions
from service.mavlink.dialect import mavlink
from service.mavlink.link import MavlinkLink
from service.mavlink.protocol import MissionClient, compare_missions
from service.mavlink.upload import UploadRequest, upload_plan
from sitl_mock.lossy_link import LossModel, LossyRelay
from sitl_mock.vehicle import MockVehicle, VehicleConfig
from tests.conftest import free_udp_port

CLEAN = LossModel(loss=0.0, duplicate=0.0, reorder=0.0)
#: Nothing gets through (the model takes probabilities below 1).
CUT = LossModel(loss=0.999999, duplicate=0.0, reorder=0.0)


def _popup(plan: MissionPlan, beside_s: float) -> dict[str, object]:
    north, east = point_beside(plan.to_document(), beside_s, -12.0)
    return {"add_radars": [{"name": "R4", "north_km": north, "east_km": east}]}


def test_a_popup_is_spliced_through_a_20_percent_lossy_radio(fig9_plan: MissionPlan) -> None:
    """Telemetry, upload and read-back all through 20 % loss, 5 % duplicates, 5 % reordering.

    At 20x, the pop-up at 100 s with R4 beside the track at 1150 s, the handover 800 s on
    (40 s of wall time: through this radio a 300-item upload takes 2-5 s and its read-back
    2-4 s, the vehicle NACKing duplicates and re-requesting a lost request only after 1 s, as
    ArduPilot does, and the client pushing the next items on a NACK; with the handover 500 s on,
    one run in six failed in a way not caught, so the margin stays).
    """
    plan = fig9_plan.to_document()
    schedule = UpdateSchedule.model_validate(
        {"updates": [{"at_s": 100.0, "id": "popup", "update": _popup(fig9_plan, 1150.0)}]}
    )
    vehicle_port = free_udp_port()
    config = VehicleConfig(autopilot="ardupilot", time_scale=20.0)
    lossy = LossModel(loss=0.2, duplicate=0.05, reorder=0.05)
    with (
        MockVehicle(f"udpin:127.0.0.1:{vehicle_port}", config) as vehicle,
        LossyRelay(vehicle_port, lossy, seed=7) as relay,
    ):
        connection = f"udpout:127.0.0.1:{relay.listen_port}"
        report = fly(
            plan, UploadRequest(connection), schedule, until_s=950.0,
            lead=HandoverLead(floor_s=800.0),
        )  # fmt: skip
        [record] = report.records
        assert record.outcome == "spliced", record.line()
        with MavlinkLink(connection) as link:
            link.wait_heartbeat(10.0)
            held = MissionClient(link).download()
        assert relay.stats.dropped > 200, relay.stats
    assert compare_missions(report.items, held, "ardupilot") == []
    assert compare_missions(report.items, vehicle.mission) == []  # as stored
    assert any(r.name == "R4" for r in report.plan.scenario.radars)


def test_a_vehicle_silent_in_mid_splice_keeps_the_mission_in_force(
    fig9_plan: MissionPlan,
) -> None:
    """The radio drops everything for 3 s from the 50th item of the spliced mission's upload.

    The vehicle gives the partial upload up and keeps its mission (as ArduPilot does, its
    upload timer); the live mission keeps the plan in force and says so; read back afterwards,
    the vehicle holds exactly the mission in force, and it is still flying it in AUTO.
    """
    plan = fig9_plan.to_document()
    vehicle_port = free_udp_port()
    watch = {"armed": False, "items": 0}

    def tamper(data: bytes) -> bytes:
        # MAVLink 2: the message id is the 24 bits after magic, len, flags, seq, sysid, compid.
        is_item = data[:1] == b"\xfd" and int.from_bytes(data[7:10], "little") == (
            mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT
        )
        if watch["armed"] and is_item:
            watch["items"] += 1
            if watch["items"] == 50:
                relay.model = CUT
                threading.Timer(3.0, lambda: setattr(relay, "model", CLEAN)).start()
        return data

    config = VehicleConfig(autopilot="ardupilot", time_scale=40.0)
    with (
        MockVehicle(f"udpin:127.0.0.1:{vehicle_port}", config) as vehicle,
        LossyRelay(vehicle_port, CLEAN, tamper=tamper) as relay,
    ):
        request = UploadRequest(f"udpout:127.0.0.1:{relay.listen_port}", verify=True, start=True)
        outcome = upload_plan(plan, request)
        with MavlinkLink(request.connection) as link:
            link.wait_heartbeat(10.0)
            live = LiveMission(
                link, plan, outcome.conversion, ConversionOptions("ardupilot"),
                HandoverLead(floor_s=400.0),
            )  # fmt: skip
            while (live.plan_time_now_s or 0.0) < 500.0:
                live.poll(0.25)
            watch["armed"] = True
            update = MissionUpdate.model_validate(_popup(fig9_plan, 1150.0))
            record = live.apply(update, "popup")
            watch["armed"] = False
            assert watch["items"] >= 50, watch
            assert record.outcome == "failed", record.line()
            assert "MissionTimeoutError" in record.reason or "restored" in record.reason
            # The plan flown stays, under the threats in force: R4 is there all the same.
            assert live.in_force is outcome.conversion and live.plan.legs == plan.legs
            assert any(r.name == "R4" for r in live.plan.scenario.radars)
            time.sleep(0.5)
            held = MissionClient(link).download()
            state = live.poll(1.0)
    problems = compare_missions(outcome.conversion.items, held, "ardupilot")
    assert problems == [], (record.line(), problems[:4], vehicle.events[-6:])
    assert compare_missions(outcome.conversion.items, vehicle.mission) == []  # as stored
    assert state.mode == "AUTO" and not vehicle.finished
    assert any("abandoned" in e for e in vehicle.events), vehicle.events[-5:]


def test_a_late_replan_is_made_again_with_the_lead_it_measured(fig9_plan: MissionPlan) -> None:
    """A lead far too short (a re-plan measured at 5 ms): the vehicle passes the handover while
    the pop-up's first re-plan solves, keeps its mission, and the second try, from the plan the
    update was made for with the lead the first measured, splices the mission that avoids R4.
    """
    plan = fig9_plan.to_document()
    schedule = UpdateSchedule.model_validate(
        {"updates": [{"at_s": 100.0, "id": "popup", "update": _popup(fig9_plan, 600.0)}]}
    )
    port = free_udp_port()
    config = VehicleConfig(autopilot="ardupilot", time_scale=40.0)
    with MockVehicle(f"udpin:127.0.0.1:{port}", config):
        connection = f"udpout:127.0.0.1:{port}"
        report = fly(
            plan, UploadRequest(connection), schedule, until_s=450.0,
            lead=HandoverLead(floor_s=0.0, margin=3.0, measured_s=[0.005]),
        )  # fmt: skip
        with MavlinkLink(connection) as link:
            link.wait_heartbeat(10.0)
            held = MissionClient(link).download()
    late, again = report.records
    assert late.outcome == "late" and "made again" in late.reason, late.line()
    assert again.outcome == "spliced", again.line()
    assert late.handover_time_s is not None and again.handover_time_s is not None
    assert again.handover_time_s > late.handover_time_s
    # Its total runs from the update: the late try's, then its own steps.
    assert again.timings_s["late try"] == late.total_s
    assert again.total_s > late.total_s + again.timings_s["solve"]
    assert compare_missions(report.items, held, "ardupilot") == []
    assert [r.name for r in report.plan.scenario.radars].count("R4") == 1
    print(f"{late.line()}\n{again.line()}")
