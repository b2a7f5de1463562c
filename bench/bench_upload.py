"""Upload benchmark: 300 items to the mock vehicle (a script, not a test).

Run: .venv/bin/python bench/bench_upload.py [--repeats N]
Rows, all measured in this run on loopback UDP with the spec's default timeouts:
- lowobs uploader -> mock, clean link (median, p90);
- lowobs uploader -> mock through the lossy relay (20 % loss, 5 % duplication, 5 % reordering);
- MAVSDK's MissionRaw client -> the same mock, clean link;
and the ratio of the medians.
"""

from __future__ import annotations

import argparse
import socket
import statistics
import time

import numpy as np
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mission_raw import MissionItem as RawItem
from mavsdk.plugins.mission_raw import MissionRaw

from service.mavlink.items import MissionItem, straight_line_items
from service.mavlink.link import MavlinkLink
from service.mavlink.protocol import MissionClient
from sitl_mock.lossy_link import LossModel, LossyRelay
from sitl_mock.vehicle import MockVehicle, VehicleConfig

N_ITEMS = 300


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def _items() -> list[MissionItem]:
    return straight_line_items(N_ITEMS)


def ours(repeats: int, lossy: bool) -> list[float]:
    """Upload times of our uploader (one fresh vehicle per run)."""
    times = []
    for seed in range(repeats):
        port = _port()
        with MockVehicle(f"udpin:127.0.0.1:{port}", VehicleConfig(capacity=1000)):
            relay = LossyRelay(port, LossModel(0.2, 0.05, 0.05), seed).start() if lossy else None
            target = relay.listen_port if relay else port
            try:
                with MavlinkLink(f"udpout:127.0.0.1:{target}") as link:
                    link.wait_heartbeat(10.0)
                    report = MissionClient(link).upload(_items())
                    times.append(report.duration_s)
            finally:
                if relay:
                    relay.stop()
    return times


def mavsdk(repeats: int) -> list[float]:
    """Upload times of MAVSDK's MissionRaw client to the same mock."""
    times = []
    raw_items = [RawItem(*it.fields()) for it in _items()]
    for _ in range(repeats):
        port = _port()
        with MockVehicle(f"udpin:127.0.0.1:{port}", VehicleConfig(capacity=1000)) as vehicle:
            ground = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            try:
                ground.add_any_connection(f"udpout://127.0.0.1:{port}")
                system = ground.first_autopilot(10.0)
                client = MissionRaw(system)
                t0 = time.perf_counter()
                client.upload_mission(raw_items)
                times.append(time.perf_counter() - t0)
                assert len(vehicle.mission) == N_ITEMS
            finally:
                ground.destroy()
    return times


def main() -> None:
    """Run and print the table."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    rows = {
        "lowobs, clean loopback": ours(args.repeats, lossy=False),
        "lowobs, 20 % loss + dup + reorder": ours(args.repeats, lossy=True),
        "MAVSDK MissionRaw, clean loopback": mavsdk(args.repeats),
    }
    print(f"{N_ITEMS}-item upload to the mock vehicle, {args.repeats} runs each, spec timeouts")
    print(f"{'case':<36}{'median s':>10}{'p90 s':>10}")
    for case, values in rows.items():
        print(f"{case:<36}{statistics.median(values):>10.3f}{np.percentile(values, 90):>10.3f}")
    clean = statistics.median(rows["lowobs, clean loopback"])
    theirs = statistics.median(rows["MAVSDK MissionRaw, clean loopback"])
    lossy = statistics.median(rows["lowobs, 20 % loss + dup + reorder"])
    print(f"MAVSDK / lowobs (clean): {theirs / clean:.2f}x; lossy / clean: {lossy / clean:.1f}x")


if __name__ == "__main__":
    main()
