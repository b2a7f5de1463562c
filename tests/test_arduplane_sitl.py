"""Against the real autopilot: ArduPlane SITL (skipped where it is not installed).

What ArduPlane does with a mission is the judge of what verification accepts and of how the mock
reads missions back (its README: ../shared/ardupilot-sitl).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from planner.mission import MissionPlan
from service.cli import main
from service.mavlink.conversion import convert_plan
from service.mavlink.items import MissionItem
from service.mavlink.link import MavlinkLink
from service.mavlink.protocol import MissionClient, compare_missions
from sitl_mock.vehicle import MockVehicle, VehicleConfig
from tests.conftest import ArduPlaneSitl, free_udp_port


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
