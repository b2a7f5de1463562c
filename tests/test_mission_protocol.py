"""The mission protocol over real loopback UDP: our uploader, our mock, MAVSDK and MAVProxy."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from planner.mission import MissionPlan
from service.mavlink.conversion import convert_plan
from service.mavlink.dialect import mavlink
from service.mavlink.files import to_wpl
from service.mavlink.items import MissionItem, read_back, straight_line_items
from service.mavlink.link import Heartbeat, MavlinkError, MavlinkLink, signing_key
from service.mavlink.protocol import (
    MissionClient,
    MissionRejectedError,
    MissionTimeoutError,
    ProtocolTimeouts,
    RoundTripTimer,
    compare_missions,
    verify,
)
from service.mavlink.upload import ThrottledProgress, UploadRequest, upload_plan
from sitl_mock.lossy_link import LossModel, LossyRelay
from sitl_mock.vehicle import MockVehicle, VehicleConfig
from tests.conftest import free_udp_port

#: Loopback answers in well under a millisecond; tests run the spec's logic 12x faster where
#: only the retry arithmetic matters (the silent-vehicle test keeps the spec's own timing).
FAST = ProtocolTimeouts(reply_s=0.2, item_s=0.02)


def waypoints(count: int) -> list[MissionItem]:
    """``count`` NAV_WAYPOINTs on a line near 35 N 117 W."""
    return straight_line_items(count)


@contextmanager
def vehicle_and_client(
    config: VehicleConfig | None = None,
    timeouts: ProtocolTimeouts = FAST,
    vehicle_key: bytes | None = None,
    client_key: bytes | None = None,
) -> Iterator[tuple[MockVehicle, MissionClient]]:
    """A mock vehicle on a free port and a connected client."""
    port = free_udp_port()
    with (
        MockVehicle(f"udpin:127.0.0.1:{port}", config, key=vehicle_key) as vehicle,
        MavlinkLink(f"udpout:127.0.0.1:{port}", key=client_key) as link,
    ):
        link.wait_heartbeat(5.0)
        yield vehicle, MissionClient(link, timeouts)


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_upload_download_set_current_clear(autopilot: str) -> None:
    items = waypoints(40)
    config = VehicleConfig(autopilot=autopilot)  # type: ignore[arg-type]
    # No resend on a lossless link needs a wait a busy machine cannot overrun: the spec's fixed
    # 250 ms per item. FAST's adaptive wait (10-20 ms here) re-sent twice in CI with the suite's
    # other worker and a SITL beside it; its retries are what the lossy-link tests are about.
    with vehicle_and_client(config, replace(FAST, item_s=0.25, adaptive=False)) as (
        vehicle,
        client,
    ):
        report = client.upload(items)
        assert report.resends == 0
        assert vehicle.mission == items
        assert compare_missions(items, client.download(), autopilot) == []  # type: ignore[arg-type]
        client.set_current(7)
        assert vehicle.current == 7
        client.clear()
        assert vehicle.mission == [] and client.download() == []


def test_rejected_uploads_keep_the_previous_mission() -> None:
    first = waypoints(10)
    with vehicle_and_client(VehicleConfig(autopilot="px4", capacity=50)) as (vehicle, client):
        client.upload(first)
        with pytest.raises(MissionRejectedError, match="NO_SPACE") as too_many:
            client.upload(waypoints(51))
        assert too_many.value.result == mavlink.MAV_MISSION_NO_SPACE
        unsupported = waypoints(5)
        unsupported[3] = MissionItem(3, 6, 82, 0, 1, 0, 0, 0, 0, 350_000_000, -1_170_000_000, 1.0)
        with pytest.raises(MissionRejectedError, match="UNSUPPORTED"):
            client.upload(unsupported)  # NAV_SPLINE_WAYPOINT
        bad_frame = waypoints(5)
        bad_frame[2] = MissionItem(
            2, 6, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1, 200, -1, 0, 0, 0, 0.0
        )  # PX4 takes DO_CHANGE_SPEED only in MAV_FRAME_MISSION
        with pytest.raises(MissionRejectedError, match="UNSUPPORTED_FRAME"):
            client.upload(bad_frame)
        assert vehicle.mission == first
        assert compare_missions(first, client.download()) == []


def test_a_silent_vehicle_times_out_within_the_spec_retry_budget() -> None:
    """Default timing: 1.5 s for a reply, 5 retries -> a typed error after about 9 s."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))
        port = silent.getsockname()[1]
        with MavlinkLink(f"udpout:127.0.0.1:{port}") as link:
            link.target_system, link.target_component = 1, 1
            client = MissionClient(link)  # the spec's defaults
            started = time.monotonic()
            with pytest.raises(MissionTimeoutError, match="silent through 5 retries"):
                client.upload(waypoints(3))
            elapsed = time.monotonic() - started
        received = 0
        silent.settimeout(0.1)
        try:
            while True:
                silent.recv(4096)
                received += 1
        except TimeoutError:
            pass
    assert 1.5 * 6 - 0.1 <= elapsed <= 1.5 * 6 + 1.0
    assert received >= 6  # MISSION_COUNT and its 5 re-sends (and heartbeats) reached the port


def _lossy_run(seed: int, items: list[MissionItem]) -> tuple[bool, str, float]:
    vehicle_port = free_udp_port()
    config = VehicleConfig()  # ArduPilot: a lost request is re-requested after 1 s
    with (
        MockVehicle(f"udpin:127.0.0.1:{vehicle_port}", config) as vehicle,
        LossyRelay(vehicle_port, LossModel(loss=0.2, duplicate=0.05, reorder=0.05), seed) as relay,
        MavlinkLink(f"udpout:127.0.0.1:{relay.listen_port}") as link,
    ):
        link.wait_heartbeat(10.0)
        client = MissionClient(link)  # the shipped timeouts: the spec's, adaptive per item
        started = time.monotonic()
        try:
            client.upload(items)
            verify(client, items)
        except Exception as exc:  # reported per seed below
            held = len(vehicle.mission)
            return False, f"seed {seed}: {exc!r}; vehicle: {vehicle.events[-3:]}, {held} held", 0.0
        ok = vehicle.mission == items and relay.stats.dropped > 100 and relay.stats.reordered > 10
        return ok, f"seed {seed}: stats {relay.stats}", time.monotonic() - started


def test_300_items_through_a_20_percent_lossy_link_20_of_20() -> None:
    items = waypoints(300)
    with ThreadPoolExecutor(5) as pool:
        results = list(pool.map(lambda seed: _lossy_run(seed, items), range(20)))
    failures = [message for ok, message, _ in results if not ok]
    assert failures == []


def test_signed_link() -> None:
    key = signing_key("correct horse battery staple")
    with vehicle_and_client(vehicle_key=key, client_key=key) as (vehicle, client):
        client.upload(waypoints(5))
        assert len(vehicle.mission) == 5
    # Unsigned messages are dropped by a signing vehicle: the upload cannot get through.
    with vehicle_and_client(vehicle_key=key, client_key=None) as (vehicle, client):
        with pytest.raises(MissionTimeoutError):
            client.upload(waypoints(5))
        assert vehicle.mission == []


def test_our_uploader_to_mavsdk_mission_raw_server() -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw_server import MissionRawServer

    items = waypoints(25)
    port = free_udp_port()
    server_side = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
    try:
        assert int(server_side.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0
        server = MissionRawServer(server_side.server_component())
        received: list[tuple[Any, Any]] = []
        arrived = threading.Event()

        def incoming(result: Any, plan: Any, _: Any) -> None:
            received.append((result, plan))
            arrived.set()

        server.subscribe_incoming_mission(incoming)
        with MavlinkLink(f"udpout:127.0.0.1:{port}") as link:
            link.wait_heartbeat(10.0)
            MissionClient(link).upload(items)
            assert arrived.wait(5.0)
        result, plan = received[0]
        assert int(result) == 1  # MissionRawServerResult.SUCCESS
        got = [MissionItem.of(m) for m in plan.mission_items]
        assert compare_missions(items, got) == []
    finally:
        server_side.destroy()


def test_mavsdk_mission_raw_client_to_our_mock() -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw import MissionItem as RawItem
    from mavsdk.plugins.mission_raw import MissionRaw

    items = waypoints(25)
    port = free_udp_port()
    with MockVehicle(f"udpin:127.0.0.1:{port}", VehicleConfig(autopilot="px4")) as vehicle:
        ground = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            assert int(ground.add_any_connection(f"udpout://127.0.0.1:{port}")) == 0
            system = ground.first_autopilot(10.0)
            assert system is not None
            raw = MissionRaw(system)
            raw.upload_mission([RawItem(*it.fields()) for it in items])
            assert compare_missions(items, vehicle.mission) == []
            downloaded = raw.download_mission()
            back = [MissionItem.of(m) for m in downloaded]
            assert compare_missions(items, back) == []
        finally:
            ground.destroy()


def test_mavproxy_loads_our_wpl_and_uploads_it_to_the_mock(
    fig7_plan: MissionPlan, tmp_path: Path
) -> None:
    conversion = convert_plan(fig7_plan)
    path = tmp_path / "fig7.waypoints"
    path.write_text(to_wpl(conversion.items))
    port = free_udp_port()
    mavproxy = Path(sys.executable).with_name("mavproxy.py")
    with MockVehicle(f"udpin:127.0.0.1:{port}") as vehicle:
        proc = subprocess.Popen(
            [str(mavproxy), f"--master=udpout:127.0.0.1:{port}"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            cwd=tmp_path, env={**os.environ, "HOME": str(tmp_path)},
        )  # fmt: skip
        assert proc.stdin is not None and proc.stdout is not None
        try:
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                if "online system" in proc.stdout.readline():
                    break
            proc.stdin.write(f"wp load {path}\n")
            proc.stdin.flush()
            while time.monotonic() < deadline and len(vehicle.mission) != len(conversion.items):
                time.sleep(0.1)
        finally:
            proc.terminate()
            proc.communicate(timeout=20)
        assert compare_missions(conversion.items, vehicle.mission) == []


def test_an_upload_cut_off_midway_leaves_the_previous_mission() -> None:
    """The link dies during an upload: the uploader times out, the vehicle keeps what it had."""
    first, second = waypoints(10), waypoints(200)
    vehicle_port = free_udp_port()
    config = VehicleConfig(item_timeout_s=0.02, upload_timeout_s=0.1)
    with (
        MockVehicle(f"udpin:127.0.0.1:{vehicle_port}", config) as vehicle,
        LossyRelay(vehicle_port, LossModel(loss=0.0, duplicate=0.0, reorder=0.0)) as relay,
        MavlinkLink(f"udpout:127.0.0.1:{relay.listen_port}") as link,
    ):
        link.wait_heartbeat(5.0)
        client = MissionClient(link, FAST)
        client.upload(first)

        def cut(done: int, total: int) -> None:
            if done == 50:
                relay.model = LossModel(loss=0.999999, duplicate=0.0, reorder=0.0)

        with pytest.raises(MissionTimeoutError):
            client.upload(second, progress=cut)
        time.sleep(0.3)  # the vehicle gives up after its own (shortened) upload timeout
        assert vehicle.mission == first
        assert any("abandoned" in event for event in vehicle.events)


def test_arduplanes_read_back_form_as_seen_on_sitl() -> None:
    """What ArduPlane SITL returned for our items (tests/test_arduplane_sitl.py checks it live)."""
    waypoint = MissionItem(2, 6, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 69.5, 0, 0, 1, 2, 100.0)
    speed = MissionItem(1, 2, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1, 249.59, -1, 0, 0, 0, 0.0)
    assert read_back("ardupilot", waypoint) == replace(waypoint, frame=3, param2=69.0)
    assert read_back("ardupilot", replace(waypoint, param2=300.0)).param2 == 255.0
    assert read_back("ardupilot", speed) == replace(speed, frame=0)
    assert read_back("px4", waypoint) == waypoint and read_back(None, speed) == speed
    # The mock answers a download in that form, and verification accepts it as the same mission.
    items = [MissionItem(0, 0, 16, 1, 1, 0, 0, 0, 0, 350_000_000, -1_170_000_000, 0.0), speed,
             waypoint]  # fmt: skip
    with vehicle_and_client(VehicleConfig(autopilot="ardupilot")) as (_, client):
        client.upload(items)
        back = client.download()
        assert [(it.frame, it.param2) for it in back[1:]] == [(0, pytest.approx(249.59)), (3, 69.0)]
        assert compare_missions(items, back, "ardupilot") == []
        assert compare_missions(items, back) != []


def test_the_item_timeout_follows_the_measured_round_trip_within_the_spec() -> None:
    timer = RoundTripTimer(ProtocolTimeouts())
    assert timer.item_timeout_s == 0.25  # nothing measured: the spec's 250 ms
    for rtt in (0.004, 0.005, 0.006, 0.9):  # a held-back packet does not pull it up
        timer.measured(rtt)
    assert timer.item_timeout_s == pytest.approx(3 * 0.0055)
    timer.measured(0.001)
    assert timer.item_timeout_s == pytest.approx(0.015)  # 3 x median 5 ms
    slow = RoundTripTimer(ProtocolTimeouts())
    for rtt in (0.2, 0.3, 0.25):  # a radio link: capped at the spec's value
        slow.measured(rtt)
    assert slow.item_timeout_s == 0.25
    fixed = RoundTripTimer(ProtocolTimeouts(adaptive=False))
    fixed.measured(0.001)
    assert fixed.item_timeout_s == 0.25
    floor = RoundTripTimer(ProtocolTimeouts())
    floor.measured(1e-4)
    assert floor.item_timeout_s == 0.01
    with pytest.raises(ValueError, match=r"min_item_s: got 0\.5"):
        ProtocolTimeouts(min_item_s=0.5)


class _ReRequestingVehicle:
    """A vehicle that re-requests the awaited item on any item out of sequence (PX4 before
    1.12 did), and answers the request after item ``slow_seq`` only after ``delay_s``."""

    def __init__(self, port: int, slow_seq: int, delay_s: float) -> None:
        self.link = MavlinkLink(
            f"udpin:127.0.0.1:{port}", source_system=1, source_component=1,
            heartbeat=Heartbeat(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_PX4),
        )  # fmt: skip
        self.slow_seq, self.delay_s = slow_seq, delay_s
        self.items_received = 0
        self.mission: list[MissionItem] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def _serve(self) -> None:
        count, slowed = 0, False
        while not self._stop.is_set():
            try:
                msg = self.link.recv(("MISSION_COUNT", "MISSION_ITEM_INT"), 0.05)
            except MavlinkError:
                continue
            peer = (msg.get_srcSystem(), msg.get_srcComponent())
            if msg.get_type() == "MISSION_COUNT":
                count, self.mission = int(msg.count), []
                self.link.send("mission_request_int", *peer, 0, 0)
                continue
            self.items_received += 1
            expected = len(self.mission)
            if int(msg.seq) == expected:
                self.mission.append(MissionItem.of(msg))
                if expected == self.slow_seq and not slowed:
                    slowed = True
                    time.sleep(self.delay_s)  # the client re-sends the item meanwhile
                expected += 1
            if expected == count:
                self.link.send("mission_ack", *peer, mavlink.MAV_MISSION_ACCEPTED, 0)
            else:
                self.link.send("mission_request_int", *peer, expected, 0)

    def __enter__(self) -> _ReRequestingVehicle:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.link.close()


def test_a_vehicle_that_re_requests_on_duplicates_gets_each_item_about_once() -> None:
    """One late request makes the client re-send an item; each copy then draws a request.

    Answering every such request again sent every later item once per copy (seen against our
    own mock, which re-requested like this: 92 s for 230 items in CI); a request for an item
    sent within the spec's 250 ms is not answered again.
    """
    items = waypoints(60)
    port = free_udp_port()
    with (
        _ReRequestingVehicle(port, slow_seq=5, delay_s=0.4) as vehicle,
        MavlinkLink(f"udpout:127.0.0.1:{port}") as link,
    ):
        link.wait_heartbeat(5.0)
        report = MissionClient(link).upload(items)
        time.sleep(0.3)  # anything still in flight reaches the vehicle
    assert vehicle.mission == items
    assert report.resends >= 1  # the late request did make the client re-send
    extra = vehicle.items_received - len(items)
    assert extra <= report.resends + 2, (extra, report.resends, report.duplicate_requests)


def test_a_lost_request_on_a_nack_only_vehicle_is_recovered_by_the_client() -> None:
    """ArduPilot NACKs an item it holds and re-requests a lost request only on its own timer.

    The vehicle's request for item 6 is lost. The client's timer re-sends item 5, the vehicle
    NACKs it, and the client sends item 6 unrequested, which the vehicle takes: it never has to
    re-request (its timer here 5 s, so that only a recovery by the client fits the upload).
    """
    items = waypoints(20)
    vehicle_port = free_udp_port()
    requests_for_6: list[bytes] = []

    def drop_first_request_for_6(data: bytes) -> bool:
        # MAVLink 2: message id in bytes 7-9; MISSION_REQUEST_INT's seq leads its payload.
        is_request = (
            int.from_bytes(data[7:10], "little") == mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT
        )
        if data[:1] == b"\xfd" and is_request and int.from_bytes(data[10:12], "little") == 6:
            requests_for_6.append(data)
            return len(requests_for_6) == 1
        return False

    config = VehicleConfig(item_timeout_s=5.0)
    with (
        MockVehicle(f"udpin:127.0.0.1:{vehicle_port}", config) as vehicle,
        LossyRelay(
            vehicle_port, LossModel(0.0, 0.0, 0.0), drop_down=drop_first_request_for_6
        ) as relay,
        MavlinkLink(f"udpout:127.0.0.1:{relay.listen_port}") as link,
    ):
        link.wait_heartbeat(5.0)
        report = MissionClient(link).upload(items)
    assert vehicle.mission == items
    assert len(requests_for_6) == 1, "the vehicle had to re-request item 6"
    assert report.pushed >= 1 and report.resends >= 1, report


def test_an_upload_reports_every_transfer_item_by_item(fig7_plan: MissionPlan) -> None:
    """The stages in their order, each counted 1..n of its own transfer, as the mock saw it.

    The second upload of two, so that the vehicle holds a mission to back up first.
    """
    heard: list[tuple[str, int, int]] = []
    plan, port = fig7_plan.to_document(), free_udp_port()
    request = UploadRequest(f"udpout:127.0.0.1:{port}")
    with MockVehicle(f"udpin:127.0.0.1:{port}") as vehicle:
        upload_plan(plan, request)
        before = len(vehicle.mission)
        outcome = upload_plan(plan, request, lambda *call: heard.append(call))
        held = len(vehicle.mission)
    stages = list(dict.fromkeys(stage for stage, _, _ in heard))
    assert stages == [
        "backup", "mission", "verify", "fence", "fence verify", "rally", "rally verify",
    ]  # fmt: skip
    totals = {"backup": before, "mission": outcome.items, "verify": held,
              "fence": outcome.fence_items, "fence verify": outcome.fence_items,
              "rally": outcome.rally_items, "rally verify": outcome.rally_items}  # fmt: skip
    assert min(totals.values()) > 0, totals
    for stage in stages:
        counts = [(done, total) for s, done, total in heard if s == stage]
        assert counts == [(k, totals[stage]) for k in range(1, totals[stage] + 1)], stage


def test_throttled_progress_passes_on_the_ends_of_each_stage() -> None:
    passed: list[tuple[str, int, int]] = []
    throttled = ThrottledProgress(lambda *call: passed.append(call), interval_s=3600.0)
    for stage, total in (("mission", 5), ("verify", 5)):
        for done in range(1, total + 1):
            throttled(stage, done, total)  # type: ignore[arg-type]
    assert passed == [("mission", 1, 5), ("mission", 5, 5), ("verify", 1, 5), ("verify", 5, 5)]
    every = ThrottledProgress(lambda *call: passed.append(call), interval_s=0.0)
    passed.clear()
    for done in range(1, 4):
        every("mission", done, 3)
    assert passed == [("mission", 1, 3), ("mission", 2, 3), ("mission", 3, 3)]
