"""Routes from QGroundControl .plan, QGC WPL 110 and KML files, made into scenarios.

References: the file formats as QGroundControl and MAVProxy write them (the .plan below has the
fields QGC saves for each item), our own exports read back (the waypoints they were made from),
and the geodetic place of every point and radar, which an import must not move.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d
import pytest

from planner.geodesy import geodetic_to_local, local_to_geodetic
from planner.mission import MissionPlan, plan_mission
from planner.scenario import Scenario, load_scenario
from service.cli import main
from service.mavlink.conversion import convert_plan
from service.mavlink.dialect import mavlink
from service.mavlink.files import export_text
from service.mavlink.route_import import (
    RouteImportError,
    format_of,
    import_scenario,
    read_route,
)

HOME = (35.0, -117.0, 702.5)  # lat, lon, AMSL m
#: Metres per degree of latitude and of longitude at 35 deg N (WGS-84 series, to 0.01 %).
M_PER_DEG_LAT = 110_941.0
M_PER_DEG_LON = 91_288.0


def _offset(north_m: float, east_m: float) -> tuple[float, float]:
    return HOME[0] + north_m / M_PER_DEG_LAT, HOME[1] + east_m / M_PER_DEG_LON


def _simple(command: int, jump_id: int, params: list[Any], frame: int = 3) -> dict[str, Any]:
    """One item as QGroundControl saves it (SimpleItem with its altitude fields)."""
    item: dict[str, Any] = {
        "autoContinue": True, "command": command, "doJumpId": jump_id, "frame": frame,
        "params": params, "type": "SimpleItem",
    }  # fmt: skip
    if frame == 3:
        item.update({"AMSLAltAboveTerrain": None, "Altitude": params[6], "AltitudeMode": 1})
    return item


def _qgc_plan(last: dict[str, Any] | None = None) -> dict[str, Any]:
    """A fixed-wing mission as QGC saves it: take-off, speed, three waypoints, a loiter."""
    w1, w2, w3, end = (_offset(-1500, -1000), _offset(-2600, -2200), _offset(-3200, -3900),
                       _offset(-3700, -6300))  # fmt: skip
    items = [
        _simple(mavlink.MAV_CMD_NAV_TAKEOFF, 1, [15, 0, 0, None, HOME[0], HOME[1], 120]),
        _simple(mavlink.MAV_CMD_DO_CHANGE_SPEED, 2, [0, 20, -1, 0, 0, 0, 0], frame=2),
        _simple(mavlink.MAV_CMD_NAV_WAYPOINT, 3, [0, 0, 0, None, *w1, 120]),
        _simple(mavlink.MAV_CMD_NAV_WAYPOINT, 4, [0, 0, 0, None, *w2, 120]),
        _simple(mavlink.MAV_CMD_NAV_WAYPOINT, 5, [0, 0, 0, None, *w3, 150]),
        last or _simple(mavlink.MAV_CMD_NAV_LOITER_UNLIM, 6, [0, 0, -150, None, *end, 120]),
    ]
    return {
        "fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
        "geoFence": {"circles": [{"circle": {"center": list(w2), "radius": 300.0},
                                  "inclusion": False, "version": 1}],
                     "polygons": [], "version": 2},
        "mission": {"cruiseSpeed": 20, "firmwareType": 3, "globalPlanAltitudeMode": 1,
                    "hoverSpeed": 20, "items": items, "plannedHomePosition": list(HOME),
                    "vehicleType": 1, "version": 2},
        "rallyPoints": {"points": [], "version": 2},
    }  # fmt: skip


def _geodetic(scenario: Scenario, north_km: float, east_km: float) -> tuple[float, float]:
    at = local_to_geodetic(scenario.origin, north_km, east_km)
    return float(at.lat_deg), float(at.lon_deg)


def test_a_qgc_plan_becomes_the_scenario_of_its_route_over_the_base() -> None:
    base = load_scenario("sitl")
    scenario, notes = import_scenario(json.dumps(_qgc_plan()), "plan", base, "drawn in QGC")
    assert scenario.name == "drawn in QGC"
    assert [p.name for p in scenario.route] == ["H", "W1", "W2", "W3", "W4"]
    # Each point where the file put it. Reference: the tangent plane at home (pymap3d's NED),
    # which differs from the azimuthal frame by under 1 cm within 7 km.
    lat = [HOME[0]] + [it["params"][4] for it in _qgc_plan()["mission"]["items"][2:]]
    lon = [HOME[1]] + [it["params"][5] for it in _qgc_plan()["mission"]["items"][2:]]
    ned_n, ned_e, _ = pymap3d.geodetic2ned(lat, lon, 0.0, HOME[0], HOME[1], 0.0)
    got = np.array([(p.north_km, p.east_km) for p in scenario.route]) * 1000.0
    np.testing.assert_allclose(got, np.column_stack([ned_n, ned_e]), atol=0.01)
    # and within 0.1 % of the offsets the file was drawn with (metres per degree at 35 N)
    drawn = [(0, 0), (-1500, -1000), (-2600, -2200), (-3200, -3900), (-3700, -6300)]
    np.testing.assert_allclose(got, drawn, rtol=1e-3, atol=0.01)
    assert (scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.alt_m) == HOME
    # The radars stay where they were on the Earth (to a millimetre), at their height above home.
    for before, after in zip(base.radars, scenario.radars, strict=True):
        a = _geodetic(base, before.north_km, before.east_km)
        b = _geodetic(scenario, after.north_km, after.east_km)
        assert math.hypot((a[0] - b[0]) * M_PER_DEG_LAT, (a[1] - b[1]) * M_PER_DEG_LON) < 1e-3
        assert after.up_km == before.up_km
    assert scenario.ends.takeoff and scenario.ends.finish == "loiter"
    assert scenario.ends.loiter_radius_km == pytest.approx(0.15)  # |param3|, counter-clockwise
    assert scenario.vehicle.altitude_km == pytest.approx(0.12)  # the median of 120, 120, 150, 120
    assert scenario.vehicle.initial_heading_deg is None
    assert scenario.vehicle.speed_max_km_s == base.vehicle.speed_max_km_s
    assert notes == [
        "QGroundControl .plan: 4 route points from 6 items",
        "left out (not points of the route): MAV_CMD_DO_CHANGE_SPEED x1",
        "1 geofence circle(s) left out: a fence is not a radar (the radars come from the base "
        "scenario)",
    ]


def test_an_imported_route_is_planned_around_the_zones() -> None:
    scenario, _ = import_scenario(json.dumps(_qgc_plan()), "plan", load_scenario("sitl"))
    plan = plan_mission(scenario)
    assert plan.succeeded
    assert plan.metrics.time_in_zones_s == 0.0
    assert plan.straight_line_metrics.time_in_zones_s > 0.0  # the straight H-W1-W2 crosses R1


def test_the_file_says_whether_to_take_off() -> None:
    no_takeoff = _qgc_plan()
    del no_takeoff["mission"]["items"][0]
    base = load_scenario("sitl")
    assert base.ends.takeoff
    scenario, _ = import_scenario(json.dumps(no_takeoff), "plan", base)
    assert scenario.ends.takeoff is False


def test_return_to_launch_ends_the_route_and_plans_a_return() -> None:
    rtl = _simple(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 6, [0, 0, 0, 0, 0, 0, 0], frame=2)
    route = read_route(json.dumps(_qgc_plan(last=rtl)), "plan")
    assert route.finish == "return" and len(route.points) == 3


@pytest.mark.parametrize("fmt", ["plan", "wpl", "kml"])
def test_our_own_exports_import_as_the_route_they_were_made_from(
    sitl_plan: MissionPlan, fmt: str
) -> None:
    document = sitl_plan.to_document()
    conversion = convert_plan(document)
    text = export_text(document, conversion, fmt)  # type: ignore[arg-type]
    base = sitl_plan.scenario
    scenario, _ = import_scenario(text, fmt, base)  # type: ignore[arg-type]
    # The navigation items' positions, in the base's frame: the imported route, point by point.
    expected = np.array([(w.north_km, w.east_km) for w in conversion.waypoints])
    lat, lon = zip(*(_geodetic(scenario, p.north_km, p.east_km) for p in scenario.route),
                   strict=True)  # fmt: skip
    north, east, _ = geodetic_to_local(base.origin, lat, lon)
    got = np.column_stack([north, east])
    if fmt != "kml":  # a .plan and a WPL start at home, the aircraft's place before take-off
        assert scenario.route[0].name == "H" and np.allclose(got[0], 0.0, atol=1e-6)
        got = got[1:]
    np.testing.assert_allclose(got, expected, atol=1e-3)  # 1 m
    assert scenario.ends.finish == "loiter"
    # The export's NAV_TAKEOFF; KML holds a path, not a mission: the base's take-off holds.
    assert scenario.ends.takeoff is True


def test_files_that_hold_no_route_are_refused_naming_what_was_found() -> None:
    survey = _qgc_plan()
    survey["mission"]["items"][3] = {"type": "ComplexItem", "complexItemType": "survey"}
    with pytest.raises(RouteImportError, match=r"mission\.items\[3\]\.type: got 'ComplexItem'"):
        read_route(json.dumps(survey), "plan")
    with pytest.raises(RouteImportError, match="fileType: got 'GeoJSON', expected 'Plan'"):
        read_route(json.dumps({"fileType": "GeoJSON"}), "plan")
    with pytest.raises(RouteImportError, match="expected QGC WPL 110 text"):
        read_route("QGC WPL 999\n", "wpl")
    two_paths = (
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
        + "".join(
            f"<Placemark><name>{n}</name><LineString><coordinates>-117,35,0 -117.01,35.01,0"
            "</coordinates></LineString></Placemark>"
            for n in ("out", "back")
        )
        + "</Document></kml>"
    )
    with pytest.raises(RouteImportError, match=r"got 2 paths .*\['out', 'back'\]"):
        read_route(two_paths, "kml")
    assert len(read_route(two_paths, "kml", placemark="back").points) == 2
    with pytest.raises(RouteImportError, match="placemark: got 'there'"):
        read_route(two_paths, "kml", placemark="there")
    lone = _qgc_plan()
    lone["mission"]["items"] = lone["mission"]["items"][:1]  # take-off only: home and nothing
    with pytest.raises(RouteImportError, match="route: got 1 distinct point"):
        import_scenario(json.dumps(lone), "plan", load_scenario("sitl"))
    with pytest.raises(RouteImportError, match=r"file: got 'route\.gpx', expected a name"):
        format_of("route.gpx")


def test_a_base_for_another_place_is_named_in_the_notes() -> None:
    far = _qgc_plan()
    far["mission"]["plannedHomePosition"] = [36.0, -117.0, 400.0]  # 111 km north of the base's
    for item in far["mission"]["items"]:
        if item["params"][4]:
            item["params"][4] += 1.0
    _, notes = import_scenario(json.dumps(far), "plan", load_scenario("sitl"))
    assert any(n.startswith("radar R1 is ") and "'sitl' the base scenario" in n for n in notes)


def test_the_cli_writes_the_scenario_and_says_what_it_left_out(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source = tmp_path / "drawn.plan"
    source.write_text(json.dumps(_qgc_plan()), encoding="utf-8")
    out = tmp_path / "scenario.json"
    assert main(["mission", "import", str(source), "--base", "sitl", "-o", str(out)]) == 0
    assert len(Scenario.model_validate_json(out.read_text()).route) == 5
    assert "MAV_CMD_DO_CHANGE_SPEED x1" in capsys.readouterr().err
    bad = tmp_path / "bad.plan"
    bad.write_text("{", encoding="utf-8")
    assert main(["mission", "import", str(bad)]) == 2
    assert capsys.readouterr().err.startswith("lowobs mission import: file: not JSON")
