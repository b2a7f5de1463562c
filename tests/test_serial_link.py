"""A serial link (a telemetry radio) end to end: pyserial on a pseudo-terminal pair.

The uploader opens the pty's slave side as ``/dev/pts/N,57600`` through pymavlink and pyserial;
a relay carries the master side's bytes to the mock vehicle over UDP and back, as a radio pair
carries them to an autopilot's serial port.
"""

from __future__ import annotations

import os
import select
import socket
import threading
from collections.abc import Iterator

import pytest

from planner.mission import MissionPlan
from service.mavlink.link import ConnectionStringError, check_connection_string
from service.mavlink.upload import UploadRequest, upload_plan
from sitl_mock.vehicle import MockVehicle, VehicleConfig
from tests.conftest import free_udp_port


def _relay(master: int, vehicle_port: int, stop: threading.Event) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        udp.bind(("127.0.0.1", 0))
        udp.setblocking(False)
        while not stop.is_set():
            ready, _, _ = select.select([master, udp.fileno()], [], [], 0.05)
            if master in ready:
                try:
                    udp.sendto(os.read(master, 4096), ("127.0.0.1", vehicle_port))
                except OSError:
                    return  # the slave side closed
            if udp.fileno() in ready:
                os.write(master, udp.recv(4096))


@pytest.fixture
def serial_vehicle() -> Iterator[tuple[str, MockVehicle]]:
    """A mock vehicle behind a pty pair: yields the serial connection string and the vehicle."""
    master, slave = os.openpty()
    port = free_udp_port()
    stop = threading.Event()
    with MockVehicle(f"udpin:127.0.0.1:{port}", VehicleConfig()) as vehicle:
        relay = threading.Thread(target=_relay, args=(master, port, stop), daemon=True)
        relay.start()
        try:
            yield f"{os.ttyname(slave)},57600", vehicle
        finally:
            stop.set()
            relay.join(timeout=2)
            os.close(master)
            os.close(slave)


def test_a_mission_goes_up_a_serial_link(
    serial_vehicle: tuple[str, MockVehicle], fig7_plan: MissionPlan
) -> None:
    connection, vehicle = serial_vehicle
    assert check_connection_string(connection) == connection
    outcome = upload_plan(fig7_plan.to_document(), UploadRequest(connection, verify=True))
    assert outcome.verified and len(vehicle.mission) == outcome.items
    assert vehicle.state.others[1] == outcome.conversion.geofence.fence_items  # type: ignore[union-attr]


def test_only_a_serial_device_is_opened(tmp_path: os.PathLike[str]) -> None:
    program = os.path.join(tmp_path, "bin", "pwn")
    os.makedirs(os.path.dirname(program))
    with open(program, "w") as f:
        f.write("#!/bin/sh\n")
    for connection in (f"/dev/../{program}", "/dev/null/../../etc/passwd", "/dev/nonexistent"):
        with pytest.raises(ConnectionStringError, match="not a serial device"):
            check_connection_string(connection)
