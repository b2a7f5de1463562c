"""Upload benchmark: 300 items to the mock vehicle, and to ArduPlane SITL (a script, not a test).

Run: .venv/bin/python bench/bench_upload.py [--repeats N] [--sitl tcp:127.0.0.1:5810]
Rows, all measured in this run with the spec's default timeouts:
- lowobs uploader -> mock, clean loopback UDP (median, p90);
- lowobs uploader -> mock through the lossy relay (20 % loss, 5 % duplication, 5 % reordering),
  one seed per run, each upload read back and compared (the "verified" column);
- MAVSDK's MissionRaw client -> the same mock, clean link;
- with ``--sitl``: both clients -> a running ArduPlane SITL over TCP (start one as
  ../shared/ardupilot-sitl/README says, e.g. ``arduplane --model plane -w -I5 ...`` for 5810);
and the ratios of the medians.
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
from service.mavlink.protocol import MissionClient, VerificationError, verify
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


def ours(repeats: int, lossy: bool) -> tuple[list[float], int]:
    """Upload times of our uploader (one fresh vehicle per run) and how many read back equal."""
    times, verified = [], 0
    for seed in range(repeats):
        port = _port()
        with MockVehicle(f"udpin:127.0.0.1:{port}", VehicleConfig(capacity=1000)):
            relay = LossyRelay(port, LossModel(0.2, 0.05, 0.05), seed).start() if lossy else None
            target = relay.listen_port if relay else port
            try:
                with MavlinkLink(f"udpout:127.0.0.1:{target}") as link:
                    link.wait_heartbeat(10.0)
                    client = MissionClient(link)
                    report = client.upload(_items())
                    times.append(report.duration_s)
                    try:
                        verify(client, _items())
                        verified += 1
                    except VerificationError as exc:
                        print(f"seed {seed}: {exc}")
            finally:
                if relay:
                    relay.stop()
    return times, verified


def ours_on(connection: str, repeats: int) -> list[float]:
    """Upload times of our uploader to an already running vehicle (ArduPlane SITL)."""
    with MavlinkLink(connection) as link:
        link.wait_heartbeat(10.0)
        return [MissionClient(link).upload(_items()).duration_s for _ in range(repeats)]


def mavsdk_on(connection: str, repeats: int) -> list[float]:
    """Upload times of MAVSDK's MissionRaw client to an already running vehicle."""
    raw_items = [RawItem(*it.fields()) for it in _items()]
    ground = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        kind, host, port = connection.split(":")
        ground.add_any_connection(f"{kind}out://{host}:{port}" if kind == "tcp" else connection)
        client = MissionRaw(ground.first_autopilot(20.0))
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            client.upload_mission(raw_items)
            times.append(time.perf_counter() - t0)
        return times
    finally:
        ground.destroy()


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
    parser.add_argument("--sitl", metavar="CONNECTION", help="a running ArduPlane SITL (tcp:...)")
    args = parser.parse_args()
    clean, clean_ok = ours(args.repeats, lossy=False)
    lossy, lossy_ok = ours(args.repeats, lossy=True)
    rows = {
        "lowobs -> mock, clean loopback": (clean, clean_ok),
        "lowobs -> mock, 20 % loss+dup+reorder": (lossy, lossy_ok),
        "MAVSDK -> mock, clean loopback": (mavsdk(args.repeats), None),
    }
    if args.sitl:
        rows["lowobs -> ArduPlane SITL (TCP)"] = (ours_on(args.sitl, args.repeats), None)
        rows["MAVSDK -> ArduPlane SITL (TCP)"] = (mavsdk_on(args.sitl, args.repeats), None)
    print(f"{N_ITEMS}-item upload, {args.repeats} runs each (lossy: seeds 0-{args.repeats - 1}), "
          "spec timeouts")  # fmt: skip
    print(f"{'case':<40}{'median s':>10}{'p90 s':>10}{'verified':>10}")
    for case, (values, ok) in rows.items():
        checked = "-" if ok is None else f"{ok}/{len(values)}"
        print(
            f"{case:<40}{statistics.median(values):>10.3f}{np.percentile(values, 90):>10.3f}"
            f"{checked:>10}"
        )
    median = {case: statistics.median(values) for case, (values, _) in rows.items()}
    ours_clean, theirs = (
        median["lowobs -> mock, clean loopback"],
        median["MAVSDK -> mock, clean loopback"],
    )
    lossy_median = median["lowobs -> mock, 20 % loss+dup+reorder"]
    print(f"lowobs / MAVSDK (mock, clean): {ours_clean / theirs:.2f}x; "
          f"lossy / clean: {lossy_median / ours_clean:.1f}x")  # fmt: skip
    if args.sitl:
        ratio = median["lowobs -> ArduPlane SITL (TCP)"] / median["MAVSDK -> ArduPlane SITL (TCP)"]
        print(f"lowobs / MAVSDK (ArduPlane SITL): {ratio:.2f}x")


if __name__ == "__main__":
    main()
