"""Against the real autopilot: ArduPlane SITL (skipped where it is not installed).

What ArduPlane does with a mission is the judge of what verification accepts and of how the mock
reads missions back (its README: ../shared/ardupilot-sitl).
"""

from __future__ import annotations

import itertools
import json
import math
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely

from planner.ends import flown_route
from planner.evaluation import score_track
from planner.geodesy import geodetic_to_local
from planner.limits import limit_margins
from planner.mission import MissionPlan
from planner.scenario import Origin, Vehicle
from planner.track import TrackSamples
from service.cli import main
from service.mavlink.conversion import MissionConversion, convert_plan
from service.mavlink.dialect import mavlink
from service.mavlink.items import MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MissionItem
from service.mavlink.link import LinkTimeoutError, MavlinkLink
from service.mavlink.protocol import MissionClient, compare_missions
from service.mavlink.upload import UploadRequest, upload_plan
from service.mavlink.vehicle import VehicleTarget, vehicle_state
from service.mavlink.vehicle_state import VehicleState, VehicleStateWatcher
from sitl_mock.vehicle import MockVehicle, VehicleConfig
from tests.conftest import ArduPlaneSitl, free_udp_port, mock_flown_track


def _upload_and_read_back(connection: str, items: list[MissionItem]) -> list[MissionItem]:
    with MavlinkLink(connection) as link:
        link.wait_heartbeat(10.0)
        client = MissionClient(link)
        client.upload(items)
        return client.download()


def test_fig7_uploads_and_verifies_on_arduplane(
    arduplane_sitl: ArduPlaneSitl, fig7_plan: MissionPlan, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    plan_json = tmp_path / "fig7.json"
    plan_json.write_text(fig7_plan.to_document().model_dump_json())
    upload = ["upload", str(plan_json), "--connection", arduplane_sitl.connection, "--verify"]
    # The default: the envelope check reads AIRSPEED_MAX (30 m/s) and refuses the 250 m/s plan.
    assert main(upload) == 1
    refused = capsys.readouterr().err.strip().splitlines()[-1]
    assert "EnvelopeError" in refused and "AIRSPEED_MAX: the vehicle flies at most 30" in refused
    # Turned off, the same plan uploads and verifies.
    code = main([*upload, "--no-envelope-check"])
    out = capsys.readouterr()
    assert code == 0, out.err[-2000:]
    outcome = json.loads(out.out)
    assert outcome["verified"] and outcome["items"] == len(convert_plan(fig7_plan).items)


def test_arduplanes_read_back_is_the_mission_in_its_own_form(
    arduplane_sitl: ArduPlaneSitl, fig7_plan: MissionPlan
) -> None:
    items = convert_plan(fig7_plan).items
    back = _upload_and_read_back(arduplane_sitl.connection, items)
    # Read back as sent it differs (DO_CHANGE_SPEED's frame 2 -> 0, radii in whole metres, its
    # own home at seq 0; 6 -> 3 is one frame, never a difference) ...
    literal = compare_missions(items, back)
    fields = {problem.split(":")[0].split(".", 1)[1] for problem in literal}
    assert {"frame", "param2"} <= fields and any(p.startswith("item 0.") for p in literal)
    assert not any(".frame: sent 6" in problem for problem in literal)
    # ... and it is the same mission, as ArduPilot stores it.
    assert compare_missions(items, back, "ardupilot") == []
    home_lat, home_lon, _ = arduplane_sitl.home
    assert abs(back[0].lat_deg - home_lat) < 1e-6 and abs(back[0].lon_deg - home_lon) < 1e-6
    # A real difference is named, item by item.
    changed = list(items)
    changed[5] = replace(items[5], param2=items[5].param2 + 20.0)
    problems = compare_missions(changed, back, "ardupilot")
    assert len(problems) == 1 and problems[0].startswith("item 5.param2:"), problems


def test_the_mock_reads_missions_back_as_arduplane_does(
    arduplane_sitl: ArduPlaneSitl, fig7_plan: MissionPlan
) -> None:
    items = convert_plan(fig7_plan).items
    real = _upload_and_read_back(arduplane_sitl.connection, items)
    port = free_udp_port()
    with MockVehicle(f"udpin:127.0.0.1:{port}", VehicleConfig(autopilot="ardupilot")):
        mock = _upload_and_read_back(f"udpout:127.0.0.1:{port}", items)
    # Item for item, beyond seq 0 (each vehicle's own home; the mock's is set when it flies).
    assert [replace(it, current=0) for it in mock[1:]] == [
        replace(it, current=0) for it in real[1:]
    ]


@dataclass
class FlightLog:
    """What a listener heard of a flight: positions and items reached, on the vehicle's clock."""

    samples: list[tuple[float, float, float, float]] = field(default_factory=list)
    reached: dict[int, float] = field(default_factory=dict)
    current: int = -1
    texts: list[str] = field(default_factory=list)


def _listen(connection: str, log: FlightLog, stop: threading.Event) -> None:
    """Record GLOBAL_POSITION_INT, MISSION_ITEM_REACHED and MISSION_CURRENT until ``stop``."""
    with MavlinkLink(connection) as link:
        link.wait_heartbeat(10.0)
        link.send("request_data_stream", link.target_system, link.target_component,
                  mavlink.MAV_DATA_STREAM_ALL, 10, 1)  # fmt: skip
        boot_s = 0.0
        while not stop.is_set():
            try:
                msg = link.recv(["GLOBAL_POSITION_INT", "MISSION_ITEM_REACHED",
                                 "MISSION_CURRENT", "STATUSTEXT"], 1.0)  # fmt: skip
            except LinkTimeoutError:
                continue
            kind = msg.get_type()
            if kind == "GLOBAL_POSITION_INT":
                boot_s = msg.time_boot_ms / 1000.0
                log.samples.append((boot_s, msg.lat / 1e7, msg.lon / 1e7, msg.relative_alt / 1e3))
            elif kind == "MISSION_ITEM_REACHED":
                log.reached.setdefault(int(msg.seq), boot_s)
            elif kind == "MISSION_CURRENT":
                log.current = int(msg.seq)
            else:
                log.texts.append(str(msg.text))


def _leg_times(
    conversion: MissionConversion, reached_s: dict[int, float], route: list[str]
) -> list[float]:
    """Time between reaching each route point and the next one."""
    seqs = conversion.route_point_items()
    return [reached_s[seqs[b]] - reached_s[seqs[a]] for a, b in itertools.pairwise(route)]


#: Waypoints within 30 m of the planned track: a fifth of the 150 m turn radius this plane flies.
SITL_TOLERANCE_M = 30.0
#: The mock configured as ArduPlane SITL's default plane (plane.parm: AIRSPEED_CRUISE 22,
#: AIRSPEED_MIN 10, AIRSPEED_MAX 30, ROLL_LIMIT_DEG 65; --home ...,225).
SITL_LIKE = VehicleConfig(
    cruise_speed_m_s=22.0, airspeed_min_m_s=10.0, airspeed_max_m_s=30.0, max_bank_deg=65.0,
    max_accel_m_s2=2.0, climb_rate_m_s=7.0, home_heading_deg=225.0, loiter_radius_m=80.0,
    time_scale=50.0,
)  # fmt: skip


def test_the_sitl_mission_takes_off_flies_as_planned_and_loiters_on_arduplane(
    arduplane_sitl: ArduPlaneSitl, sitl_plan: MissionPlan
) -> None:
    plan = sitl_plan.to_document()
    scenario = plan.scenario
    log, stop = FlightLog(), threading.Event()
    listener = threading.Thread(target=_listen, args=(arduplane_sitl.second_connection, log, stop))
    listener.start()
    try:
        time.sleep(2.0)  # the listener connected and asked for the streams
        outcome = upload_plan(
            plan, UploadRequest(arduplane_sitl.connection, tolerance_m=SITL_TOLERANCE_M,
                                verify=True, start=True, arm=True),
        )  # fmt: skip
        conversion = outcome.conversion
        loiter_seq = len(conversion.items) - 1
        deadline = time.monotonic() + 240.0  # about 10 min of flight at speedup 10, and margin
        while time.monotonic() < deadline and not (
            log.current == loiter_seq and log.samples
            and log.samples[-1][0] > max(log.reached.values(), default=1e9) + 60.0
        ):  # fmt: skip
            time.sleep(0.5)
        # The fence and the rally point are on the vehicle, as sent.
        with MavlinkLink(arduplane_sitl.connection) as link:
            link.wait_heartbeat(10.0)
            assert conversion.geofence is not None
            for mission_type, sent in ((1, conversion.geofence.fence_items),
                                       (2, conversion.geofence.rally_items)):  # fmt: skip
                back = MissionClient(link, mission_type=mission_type).download()
                assert compare_missions(sent, back, "ardupilot") == [] and len(back) == len(sent)
        # What `lowobs mission watch` shows of it: AUTO, armed, on the loiter, at the altitude.
        state = vehicle_state(VehicleTarget(arduplane_sitl.connection))
    finally:
        stop.set()
        listener.join(timeout=10)
    assert state.mode == "AUTO" and state.armed and state.current_seq == loiter_seq, state
    assert state.relative_alt_m is not None and abs(state.relative_alt_m - 100.0) < 20.0, state
    assert state.groundspeed_m_s is not None and state.groundspeed_m_s > 10.0, state
    assert outcome.verified and outcome.armed and outcome.fence_items == 2
    assert outcome.rally_items == 1
    assert log.current == loiter_seq, (log.current, log.texts[-10:])
    # Every waypoint reached (the take-off too), and no "Mission complete" (so no RTL). ArduPilot
    # reports only the last item completed in one step: a waypoint and the DO_CHANGE_SPEED after
    # it come as the DO's seq (GCS_Frontend::send_mission_item_reached_message).
    navs = [
        it.seq
        for it in conversion.items[1:]
        if it.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF)
    ]
    reached = {max(n for n in navs if n <= seq): at for seq, at in log.reached.items()}
    assert set(navs) <= set(reached), (sorted(set(navs) - set(reached)), log.reached)
    assert not any("Mission complete" in text for text in log.texts), log.texts
    # One sample per vehicle time, in time order (a stream may repeat a GLOBAL_POSITION_INT's
    # time, and two streams interleave theirs): np.gradient needs strictly increasing times.
    samples = sorted({s[0]: s for s in log.samples}.values())
    t = np.array([s[0] for s in samples])
    assert np.all(np.diff(t) > 0)
    north, east, _ = geodetic_to_local(
        scenario.origin, [s[1] for s in samples], [s[2] for s in samples]
    )
    seqs = conversion.route_point_items()
    route = [p.name for p in flown_route(scenario)]
    start_s, end_s = reached[seqs[route[0]]], reached[seqs[route[-1]]]
    planned = sitl_plan.samples
    line = shapely.LineString(np.column_stack([planned.north_km, planned.east_km]) * 1000.0)
    on_plan = (t >= start_s) & (t <= end_s)
    deviation = shapely.distance(line, shapely.points(north[on_plan] * 1000, east[on_plan] * 1000))
    assert deviation.max() <= 100.0, deviation.max()
    # Each leg takes the planned time to within 5 %.
    flown_legs = _leg_times(conversion, reached, route)
    planned_legs = [leg.final_time_s for leg in sitl_plan.legs]
    for flown, wanted in zip(flown_legs, planned_legs, strict=True):
        assert abs(flown - wanted) <= 0.05 * wanted, (flown_legs, planned_legs)
    # The end: circling the last point at the loiter radius (ArduPlane flies it a little wide).
    loiter = conversion.loiter
    assert loiter is not None
    circling = t > end_s + 30.0
    radius = np.hypot(north[circling] - loiter.north_km, east[circling] - loiter.east_km)
    assert circling.sum() > 50 and np.all(np.abs(radius - loiter.radius_km) < 0.1), radius
    # Not a second in any zone, from the take-off to the loiter (the reference evaluator).
    flown_track = TrackSamples(t, north, east, np.gradient(north, t), np.gradient(east, t))
    assert score_track(flown_track, scenario).time_in_zones_s == 0.0
    SITL_FLIGHT.legs_s = flown_legs
    SITL_FLIGHT.turn_radius_ratio = _turn_radius_ratio(
        flown_track, start_s, end_s, scenario.vehicle
    )
    print(
        f"SITL legs flown {flown_legs} planned {planned_legs}; "
        f"max deviation {deviation.max():.1f} m, mean {deviation.mean():.1f} m; "
        f"loiter radius {radius.min():.3f}-{radius.max():.3f} km"
    )


def _turn_radius_ratio(
    track: TrackSamples, start_s: float, end_s: float, vehicle: Vehicle
) -> float:
    """Tightest flown turn / the minimum radius, on ``track`` at 1 s from ``start_s`` to ``end_s``.

    Both flights are put on the same 1 s grid (the SITL's GLOBAL_POSITION_INT and the mock's
    own samples come at other rates), 5 s in from either end.
    """
    grid = np.arange(start_s + 5.0, end_s - 5.0, 1.0)
    north = np.interp(grid, track.t_s, track.north_km)
    east = np.interp(grid, track.t_s, track.east_km)
    one_second = TrackSamples(grid, north, east, np.gradient(north, grid), np.gradient(east, grid))
    return limit_margins(one_second, vehicle).turn_radius_ratio


@dataclass
class SitlFlight:
    """What this session's SITL flight of the ``sitl`` mission measured (empty: not flown)."""

    legs_s: list[float] = field(default_factory=list)
    turn_radius_ratio: float | None = None


#: The SITL flight's leg times and tightest turn, for the mock's flight to be held against.
SITL_FLIGHT = SitlFlight()


def test_the_mock_flies_the_sitl_mission_in_arduplanes_leg_times(sitl_plan: MissionPlan) -> None:
    if not SITL_FLIGHT.legs_s:
        pytest.skip("needs the ArduPlane SITL flight of this session (the test above)")
    port = free_udp_port()
    with MockVehicle(f"udpin:127.0.0.1:{port}", SITL_LIKE) as vehicle:
        outcome = upload_plan(
            sitl_plan.to_document(),
            UploadRequest(
                f"udpout:127.0.0.1:{port}",
                tolerance_m=SITL_TOLERANCE_M,
                verify=True,
                start=True,
                arm=True,
            ),
        )
        assert vehicle.wait_finished(60.0)
    reached = dict(zip(vehicle.state.reached, vehicle.state.reached_at_s, strict=True))
    route = [p.name for p in flown_route(sitl_plan.scenario)]
    mock_legs = _leg_times(outcome.conversion, reached, route)
    for mock, real in zip(mock_legs, SITL_FLIGHT.legs_s, strict=True):
        assert abs(mock - real) <= 0.05 * real, (mock_legs, SITL_FLIGHT.legs_s)
    # Its turns: the tightest flown turn within 0.05 of ArduPlane's on the same mission. The
    # mock flies 0.862 every time; five SITL flights 0.865-0.870 here and 0.897 in CI. A mock
    # with AP_L1_Control's line-through-B aim and a 0.5 s roll lag flew 0.834, further from the
    # real plane than this one.
    seqs = outcome.conversion.route_point_items()
    mock_turn = _turn_radius_ratio(
        mock_flown_track(sitl_plan.scenario.origin, vehicle),
        reached[seqs[route[0]]], reached[seqs[route[-1]]], sitl_plan.scenario.vehicle,
    )  # fmt: skip
    sitl_turn = SITL_FLIGHT.turn_radius_ratio
    assert sitl_turn is not None
    print(
        f"mock legs {mock_legs} SITL legs {SITL_FLIGHT.legs_s}; tightest turn {mock_turn:.3f} "
        f"of the minimum radius, SITL {sitl_turn:.3f}"
    )
    assert abs(mock_turn - sitl_turn) <= 0.05, (mock_turn, sitl_turn)


def _circle_centre(samples: list[tuple[float, float, float, float]], origin: Origin) -> tuple[
    float, float
]:  # fmt: skip
    """Centre (north, east km) of the circle through the positions ``samples``.

    A least-squares (Kasa) fit: exact for points on a circle, however much of it they cover.
    """
    assert len(samples) > 20, len(samples)
    north, east, _ = geodetic_to_local(origin, [s[1] for s in samples], [s[2] for s in samples])
    design = np.column_stack([2 * north, 2 * east, np.ones(north.size)])
    (cn, ce, _), *_ = np.linalg.lstsq(design, north**2 + east**2, rcond=None)
    return float(cn), float(ce)


def test_arduplane_flies_the_item_it_flies_through_an_upload_until_it_is_set_current(
    arduplane_sitl: ArduPlaneSitl, sitl_plan: MissionPlan
) -> None:
    """What the mock does in flight (test_inflight_upload.py), on the real autopilot.

    After the flight above the plane circles the mission's last item in AUTO. The same mission
    with that loiter 600 m east, uploaded: it keeps circling the old centre. Set current: it
    circles the new one. It never leaves AUTO. One link, as a live mission uses it: its
    positions are recorded through the watcher, which hears every message on the link, while the
    mission protocol runs on it.
    """
    if not SITL_FLIGHT.legs_s:
        pytest.skip("needs the ArduPlane SITL flight of this session (the test above)")
    origin = sitl_plan.scenario.origin
    heard: list[tuple[float, float, float, float]] = []

    def tap(msg: Any, _: VehicleState) -> None:
        if msg.get_type() == "GLOBAL_POSITION_INT":
            heard.append((msg.time_boot_ms / 1e3, msg.lat / 1e7, msg.lon / 1e7, msg.relative_alt))

    with MavlinkLink(arduplane_sitl.connection) as link:
        link.wait_heartbeat(10.0)
        watcher = VehicleStateWatcher(link, rate_hz=10.0, on_state=tap)
        client = MissionClient(link)
        held = client.download()
        loiter = held[-1]
        east = 0.6 / (111.32 * np.cos(np.radians(loiter.lat_deg)))
        moved = [*held[:-1], replace(loiter, y=loiter.y + round(east * 1e7))]
        watcher.poll(2.0)
        client.upload(moved)
        watcher.poll(1.0)
        uploaded = len(heard)
        after_upload = watcher.poll(12.0)  # about 120 s of flight at speedup 10: several circles
        kept = len(heard)
        client.set_current(loiter.seq)
        watcher.poll(8.0)  # the turn over to the new centre
        moved_over = len(heard)
        final = watcher.poll(12.0)
        ended = len(heard)
    old_n, old_e, _ = geodetic_to_local(origin, loiter.lat_deg, loiter.lon_deg)
    # Circling the old centre after the upload ...
    assert after_upload.current_seq == loiter.seq and after_upload.mode == "AUTO", after_upload
    before = _circle_centre(heard[uploaded:kept], origin)
    assert math.dist(before, (float(old_n), float(old_e))) < 0.03, before
    # ... and the new one once it is current.
    after = _circle_centre(heard[moved_over:ended], origin)
    assert math.dist(after, (float(old_n), float(old_e) + 0.6)) < 0.03, after
    assert final.mode == "AUTO" and final.current_seq == loiter.seq, final
