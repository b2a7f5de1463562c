"""fig9 end to end: planned, uploaded to the mock, started, flown, scored."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import shapely
from pymavlink import mavutil, mavwp

from planner.evaluation import score_track
from planner.geodesy import geodetic_to_local
from planner.limits import limit_margins
from planner.mission import MissionPlan
from planner.scenario import Origin
from service.cli import main
from service.mavlink.dialect import mavlink
from service.mavlink.envelope import EnvelopeError
from service.mavlink.upload import ProfileMismatchError, UploadRequest, upload_plan
from sitl_mock.vehicle import MockVehicle, VehicleConfig
from tests.conftest import free_udp_port, mock_flown_track

TOLERANCE_M = 100.0
README_MAX_DEVIATION_M = 97.0


def test_fig9_is_uploaded_started_and_flown_by_the_mock(fig9_plan: MissionPlan) -> None:
    port = free_udp_port()
    config = VehicleConfig(time_scale=1000.0)
    with MockVehicle(f"udpin:127.0.0.1:{port}", config) as vehicle:
        outcome = upload_plan(
            fig9_plan.to_document(),
            UploadRequest(f"udpout:127.0.0.1:{port}", verify=True, start=True),
        )
        assert vehicle.wait_finished(60.0)
    assert outcome.verified and outcome.started
    # Every waypoint reached, then the final NAV_LOITER_UNLIM flown (never "mission complete").
    last = len(vehicle.mission) - 1
    assert vehicle.reached[-1] == last - 1 and vehicle.current == last
    assert vehicle.state.loitering and not vehicle.complete
    flown = mock_flown_track(fig9_plan.scenario.origin, vehicle)
    planned = fig9_plan.samples
    line = shapely.LineString(np.column_stack([planned.north_km, planned.east_km]) * 1000.0)
    deviation = shapely.distance(line, shapely.points(flown.north_km * 1000, flown.east_km * 1000))
    waypoints = np.array([(w.north_km, w.east_km) for w in outcome.conversion.waypoints]) * 1000
    to_waypoint = np.min(
        np.hypot(
            flown.north_km[:, None] * 1000 - waypoints[None, :, 0],
            flown.east_km[:, None] * 1000 - waypoints[None, :, 1],
        ),
        axis=1,
    )
    away = to_waypoint > 1000.0  # "except near waypoints": outside 1 km of every waypoint
    assert away.mean() > 0.3
    # The README's figure ("max distance from the planned track 97 m"), which this measures: the
    # mock flies deterministically (96.5 m; 98.9 m before the plan of 2026-12-24); the
    # conversion's bound is 2 x 100 m.
    assert deviation[away].max() <= README_MAX_DEVIATION_M + 1.0 <= 2 * TOLERANCE_M
    # Turns, on the 1 s samples from the first minute to the loiter: the mock's L1 guidance
    # through the conversion's waypoints keeps 0.86 of the minimum radius (measured; 0.54 with
    # the 100 m tolerance's corners alone, bank-limited), and the speed its bounds. The
    # tightest is at W3, where the straight T2 -> W3 hands over to a turn at 0.97 of the limit
    # at once: the aircraft rolls in late and then turns tighter to catch up (0.92 on the plan
    # before 2026-12-24, whose W3 -> T3 turned in more gently; README, known limits).
    cruise = flown.between(flown.t_s[0] + 60.0, float(planned.t_s[-1]))
    margins = limit_margins(cruise, fig9_plan.scenario.vehicle)
    assert margins.turn_radius_ratio >= 0.85, margins
    assert margins.speed_max_ratio <= 1.01 and margins.speed_min_ratio >= 0.99, margins
    # The flight ends where the plan ends (within the last item's acceptance radius, <= 255 m;
    # the plan itself ends within its 0.5 km final radius of T3) and is scored like the plan:
    # the same expected detections within 5 %.
    end_km = planned.north_km[-1], planned.east_km[-1]
    assert np.hypot(flown.north_km[-1] - end_km[0], flown.east_km[-1] - end_km[1]) < 0.3
    flown_metrics = score_track(flown, fig9_plan.scenario)
    planned_metrics = fig9_plan.metrics
    assert abs(flown_metrics.expected_detections / planned_metrics.expected_detections - 1) < 0.05
    assert (
        flown_metrics.expected_detections
        < 0.5 * fig9_plan.straight_line_metrics.expected_detections
    )


def test_cli_export_upload_and_mock_vehicle(fig7_plan: MissionPlan, tmp_path: Path) -> None:
    plan_json = tmp_path / "fig7.json"
    plan_json.write_text(json.dumps(fig7_plan.to_json()))
    for fmt in ("wpl", "plan", "geojson"):
        out = tmp_path / f"fig7.{fmt}"
        assert main(["mission", "export", str(plan_json), "--format", fmt, "-o", str(out)]) == 0
        assert out.stat().st_size > 100
    assert out.read_text().startswith('{"type": "FeatureCollection"')
    port = free_udp_port()
    record = tmp_path / "flown.json"
    mock = subprocess.Popen(
        [
            sys.executable, "-m", "service.cli", "mock-vehicle", "--connection",
            f"udpin:127.0.0.1:{port}", "--time-scale", "2000", "--record", str(record),
            "--exit-when-complete",
        ],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        code = main(
            ["upload", str(plan_json), "--connection", f"udpout:127.0.0.1:{port}", "--verify",
             "--start"]
        )  # fmt: skip
        assert code == 0
        mock.wait(timeout=60)
    finally:
        if mock.poll() is None:
            mock.kill()
    flown = json.loads(record.read_text())
    assert flown["finished"] and not flown["complete"] and len(flown["samples"]) > 1000
    # A bad connection string is a usage error naming the field.
    assert main(["upload", str(plan_json), "--connection", "http://example.com"]) == 2


def test_a_profile_the_vehicle_does_not_run_is_refused_before_upload(
    fig7_plan: MissionPlan,
) -> None:
    port = free_udp_port()
    with MockVehicle(f"udpin:127.0.0.1:{port}", VehicleConfig(autopilot="px4")) as vehicle:
        with pytest.raises(ProfileMismatchError, match=r"profile: got 'ardupilot'.*autopilot 12"):
            upload_plan(
                fig7_plan.to_document(),
                UploadRequest(f"udpout:127.0.0.1:{port}", profile="ardupilot", verify=True),
            )
        assert vehicle.mission == [] and not any("accepted" in e for e in vehicle.events)


def test_a_refused_connection_is_one_line(
    fig7_plan: MissionPlan, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plan_json = tmp_path / "fig7.json"
    plan_json.write_text(fig7_plan.to_document().model_dump_json())
    with socket.socket() as sock:  # a port nothing listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    assert main(["upload", str(plan_json), "--connection", f"tcp:127.0.0.1:{port}"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"lowobs upload: cannot open 'tcp:127.0.0.1:{port}'"), err
    assert not any("Traceback" in line for line in err)


def test_a_plan_outside_the_vehicles_envelope_is_refused_before_upload(
    fig7_plan: MissionPlan,
) -> None:
    port = free_udp_port()
    slow = VehicleConfig(airspeed_max_m_s=30.0, max_bank_deg=20.0)  # a small plane
    with MockVehicle(f"udpin:127.0.0.1:{port}", slow) as vehicle:
        request = UploadRequest(f"udpout:127.0.0.1:{port}", verify=True)
        with pytest.raises(EnvelopeError) as refused:
            upload_plan(fig7_plan.to_document(), request)
        message = str(refused.value)
        flies = re.search(r"AIRSPEED_MAX: the vehicle flies at most 30 m/s, the plan flies up to "
                          r"([0-9.]+) m/s", message)  # fmt: skip
        # fig7 flies at its 250 m/s limit, within the 1 % the limit check allows.
        assert flies is not None and abs(float(flies.group(1)) - 250.0) <= 2.5, message
        assert "ROLL_LIMIT_DEG: the vehicle banks at most 20 deg" in message
        assert vehicle.mission == []
        outcome = upload_plan(fig7_plan.to_document(), replace(request, check_envelope=False))
        assert outcome.verified and len(vehicle.mission) == outcome.items


def test_the_mock_and_the_mission_link_load_without_the_nlp_stack() -> None:
    code = "import sys, sitl_mock.vehicle, service.mavlink.protocol; print('casadi' in sys.modules)"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "False"


def test_a_vehicles_mission_is_downloaded_cleared_and_set_from_the_cli(
    fig7_plan: MissionPlan, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    port = free_udp_port()
    with MockVehicle(f"udpin:127.0.0.1:{port}", VehicleConfig()) as vehicle:
        connection = f"udpout:127.0.0.1:{port}"
        upload_plan(fig7_plan.to_document(), UploadRequest(connection, verify=False))
        wpl = tmp_path / "held.waypoints"
        assert main(["mission", "download", connection, "-o", str(wpl)]) == 0
        loader = mavwp.MAVWPLoader()
        assert loader.load(str(wpl)) == len(vehicle.mission)
        assert main(["mission", "set-current", "5", connection]) == 0
        assert vehicle.current == 5
        held = len(vehicle.mission)
        assert main(["mission", "set-current", str(held), connection]) == 1
        assert f"seq: got {held}, expected an item of the vehicle's mission, 0..{held - 1}" in (
            capsys.readouterr().err
        )
        assert vehicle.current == 5  # refused before any command was sent
        assert main(["mission", "clear", connection]) == 0
        assert vehicle.mission == []


def test_watch_prints_mode_position_speed_and_item_once_a_period(
    fig7_plan: MissionPlan, capsys: pytest.CaptureFixture[str]
) -> None:
    port = free_udp_port()
    config = VehicleConfig(time_scale=20.0)
    with MockVehicle(f"udpin:127.0.0.1:{port}", config) as vehicle:
        connection = f"udpout:127.0.0.1:{port}"
        upload_plan(fig7_plan.to_document(), UploadRequest(connection, start=True))
        started = time.monotonic()
        assert main(["mission", "watch", connection, "--count", "3", "--period-s", "0.5"]) == 0
        took_s = time.monotonic() - started
        lines = capsys.readouterr().out.splitlines()
        assert len(lines) == 3
        assert all(line.startswith("AUTO") and " armed " in line for line in lines)
        assert main(["mission", "watch", connection, "--count", "1", "--json"]) == 0
        state = json.loads(capsys.readouterr().out)
        position = vehicle.auto.record.geodetic()
        assert position is not None
        lat, lon, _ = position
    # The printed position is the mock's, lagging by at most one GLOBAL_POSITION_INT period (0.2 s)
    # plus the reading here: under 0.5 s of flight at the printed groundspeed.
    assert state["mode"] == "AUTO" and state["armed"] is True
    north_km, east_km, _ = geodetic_to_local(
        Origin(lat_deg=lat, lon_deg=lon), state["lat_deg"], state["lon_deg"]
    )
    lag_km = 0.5 * state["groundspeed_m_s"] * config.time_scale / 1000.0
    assert float(np.hypot(north_km, east_km)) < lag_km
    assert state["groundspeed_m_s"] > 0 and 1 <= state["current_seq"] < len(vehicle.mission)
    assert 1.4 <= took_s < 8.0  # three half-second periods after the heartbeat


def test_watching_a_silent_link_is_one_line_naming_what_was_awaited(
    capsys: pytest.CaptureFixture[str],
) -> None:
    connection = f"udpout:127.0.0.1:{free_udp_port()}"
    args = ["mission", "watch", connection, "--heartbeat-timeout-s", "0.5", "--count", "1"]
    assert main(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["lowobs mission watch: LinkTimeoutError: timeout: no HEARTBEAT within 0.5 s"]


def test_each_position_sent_is_the_vehicles_at_its_time_boot_ms(fig7_plan: MissionPlan) -> None:
    """A GLOBAL_POSITION_INT's position and velocity are of the instant its time_boot_ms says.

    At 40x the mock steps its flight every 5 ms of wall time while its telemetry thread reads the
    state; read apart from the clock, a message now and then carried the next step's position
    with this step's time (0.2 s off: 50 m at fig7's speed), which put the flown track's 1 s turn
    rates up to 20 % out. Here every pair of consecutive positions must be as far apart as the
    mean of their velocities flown for the difference of their times.
    """
    port = free_udp_port()
    with MockVehicle(f"udpin:127.0.0.1:{port}", VehicleConfig(time_scale=40.0)):
        connection = f"udpout:127.0.0.1:{port}"
        upload_plan(fig7_plan.to_document(), UploadRequest(connection, start=True))
        listener = mavutil.mavlink_connection(connection, source_system=250)
        try:
            heard = []
            deadline = time.monotonic() + 4.0
            while time.monotonic() < deadline:
                # A GCS's heartbeat: the mock answers where it comes from.
                listener.mav.heartbeat_send(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
                msg = listener.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.5)
                if msg is not None:
                    heard.append(msg)
        finally:
            listener.close()
    heard = sorted({m.time_boot_ms: m for m in heard}.values(), key=lambda m: m.time_boot_ms)
    # From 1 s after the first heard: the start puts the aircraft at the first waypoint at once.
    heard = [m for m in heard if m.time_boot_ms >= heard[0].time_boot_ms + 1000]
    assert len(heard) >= 100, len(heard)
    t_s = np.array([m.time_boot_ms for m in heard]) / 1000.0
    origin = Origin(lat_deg=heard[0].lat / 1e7, lon_deg=heard[0].lon / 1e7)
    north_km, east_km, _ = geodetic_to_local(
        origin, [m.lat / 1e7 for m in heard], [m.lon / 1e7 for m in heard]
    )
    velocity = np.array([(m.vx, m.vy) for m in heard]) / 100.0  # m/s
    moved_m = np.column_stack([np.diff(north_km), np.diff(east_km)]) * 1000.0
    expected_m = 0.5 * (velocity[1:] + velocity[:-1]) * np.diff(t_s)[:, None]
    # 1 cm of position and 1 cm/s of velocity in the message, and a turn's chord: within 2 m.
    error_m = np.hypot(*(moved_m - expected_m).T)
    assert float(error_m.max()) < 2.0, (float(error_m.max()), int(np.sum(error_m >= 2.0)))
