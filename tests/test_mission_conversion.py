"""Geodesy, plan -> mission items, and the mission file exports."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d
import pytest
import shapely
from pymavlink import mavwp

from planner.geodesy import geodetic_to_local, local_to_geodetic
from planner.mission import MissionPlan
from planner.scenario import Origin
from planner.track import TrackSamples
from service.mavlink.conversion import (
    ConversionError,
    ConversionOptions,
    convert_plan,
    decimate_leg,
    densify_turns,
    read_plan,
)
from service.mavlink.files import export_text, to_geojson, to_qgc_plan, to_wpl
from service.mavlink.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
)

ORIGIN = Origin(lat_deg=35.0, lon_deg=-117.0, alt_m=700.0)


def test_geodesy_round_trip_better_than_1_cm_at_500_km() -> None:
    bearings = np.radians(np.arange(0.0, 360.0, 22.5))
    north, east = 500.0 * np.cos(bearings), 500.0 * np.sin(bearings)
    geo = local_to_geodetic(ORIGIN, north, east, 12.0)
    n, e, u = geodetic_to_local(ORIGIN, geo.lat_deg, geo.lon_deg, geo.alt_m)
    error_m = np.hypot(n - north, e - east) * 1000.0
    assert error_m.max() < 0.01
    np.testing.assert_allclose(u, 12.0, atol=1e-9)
    assert np.all(geo.alt_m == pytest.approx(ORIGIN.alt_m + 12_000.0))


def test_geodesy_at_500_km_against_an_independent_inverse() -> None:
    """The frame is azimuthal equidistant: distance and bearing from the origin are geodesic.

    Reference: Karney's geodesic inverse (geographiclib, a separate algorithm from the Vincenty
    solutions the frame is built on), on the ellipsoid: within 1 mm and 1e-9 rad at 500 km.
    """
    from geographiclib.geodesic import Geodesic

    origin = Origin(lat_deg=35.0, lon_deg=-117.0, alt_m=0.0)
    bearings = np.radians(np.arange(0.0, 360.0, 22.5))
    north, east = 500.0 * np.cos(bearings), 500.0 * np.sin(bearings)
    geo = local_to_geodetic(origin, north, east)
    for k in range(bearings.size):
        inverse = Geodesic.WGS84.Inverse(35.0, -117.0, float(geo.lat_deg[k]), float(geo.lon_deg[k]))
        assert inverse["s12"] / 1000.0 == pytest.approx(500.0, abs=1e-6)
        bearing = math.radians(inverse["azi1"]) % (2 * math.pi)
        assert abs((bearing - bearings[k] + math.pi) % (2 * math.pi) - math.pi) < 1e-9
    # And the other way: points placed by Karney's direct problem land at their (n, e).
    for k in range(bearings.size):
        direct = Geodesic.WGS84.Direct(35.0, -117.0, math.degrees(bearings[k]), 500_000.0)
        n, e, _ = geodetic_to_local(origin, [direct["lat2"]], [direct["lon2"]])
        assert math.hypot(float(n[0]) - north[k], float(e[0]) - east[k]) * 1000.0 < 1e-3


def test_geodesy_agrees_with_the_tangent_plane_near_the_origin() -> None:
    """An independent reference: within 2 km, NED (pymap3d) and our frame differ by < 1 mm.

    Both on the ellipsoid (height 0): the frame measures distance along the surface.
    """
    origin = Origin(lat_deg=35.0, lon_deg=-117.0, alt_m=0.0)
    north, east = np.array([2.0, -1.5, 0.3]), np.array([-0.7, 1.9, 2.0])
    geo = local_to_geodetic(origin, north, east)
    n, e, _ = pymap3d.geodetic2ned(geo.lat_deg, geo.lon_deg, 0.0, 35.0, -117.0, 0.0)
    assert np.max(np.hypot(n / 1000.0 - north, e / 1000.0 - east)) * 1000.0 < 1e-3


def test_a_point_on_the_origin_does_not_move_the_others() -> None:
    """pymap3d's batched vdist put every point 0.45 % off in east when one sat on the origin.

    Reference: the tangent plane (pymap3d's NED, a separate computation), within 1 mm at 2 km.
    """
    lat = np.array([35.0, 34.9927886, 35.01])
    lon = np.array([-117.0, -117.0087627, -116.99])
    n, e, _ = geodetic_to_local(Origin(lat_deg=35.0, lon_deg=-117.0), lat, lon)
    ned_n, ned_e, _ = pymap3d.geodetic2ned(lat, lon, 0.0, 35.0, -117.0, 0.0)
    assert np.max(np.hypot(n - ned_n / 1000.0, e - ned_e / 1000.0)) * 1000.0 < 1e-3
    assert n[0] == e[0] == 0.0


def _segment_distance_m(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance of each point to a polyline, by brute force over its segments (numpy only)."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    t = np.clip(
        np.einsum("psk,sk->ps", points[:, None, :] - a[None], ab) / np.sum(ab**2, axis=1), 0, 1
    )
    nearest = a[None] + t[..., None] * ab[None]
    out: np.ndarray = np.min(np.linalg.norm(points[:, None, :] - nearest, axis=2), axis=1)
    return out


@pytest.mark.parametrize("profile", ["ardupilot", "px4"])
def test_conversion_follows_the_track_and_the_profile(fig7_plan: MissionPlan, profile: str) -> None:
    options = ConversionOptions(profile=profile, tolerance_m=100.0)  # type: ignore[arg-type]
    conversion = convert_plan(fig7_plan, options)
    samples = fig7_plan.samples
    polyline = np.array([(w.north_km, w.east_km) for w in conversion.waypoints]) * 1000.0
    points = np.column_stack([samples.north_km, samples.east_km]) * 1000.0
    assert _segment_distance_m(points, polyline).max() <= 100.0 + 1e-6
    assert conversion.max_deviation_m <= 100.0 + 1e-6
    # The route's points (base, target) are waypoints.
    for point in fig7_plan.scenario.route:
        assert np.min(np.hypot(*(polyline / 1000.0 - [point.north_km, point.east_km]).T)) < 0.5
    items = conversion.items
    assert [it.seq for it in items] == list(range(len(items)))
    assert items[0].current == 1 and all(it.current == 0 for it in items[1:])
    nav = [it for it in items if it.command == MAV_CMD_NAV_WAYPOINT]
    assert not any(it.command == MAV_CMD_NAV_TAKEOFF for it in items)  # fig7 starts airborne
    speed = [it for it in items if it.command == MAV_CMD_DO_CHANGE_SPEED]
    if profile == "ardupilot":
        assert items[0].frame == 0 and items[0].command == MAV_CMD_NAV_WAYPOINT  # home slot
        nav = nav[1:]
        assert all(it.param2 <= 255.0 for it in nav)
    assert len(nav) == len(conversion.waypoints)
    assert all(it.frame == 6 and it.z == 12_000.0 for it in nav)
    # Airspeed (type 0), what both autopilots fly; in still air it is the planned ground speed.
    assert speed and all(it.frame == 2 and it.param1 == 0.0 for it in speed)
    # The mission ends circling the last planned point (fig7's target is clear of the zones).
    loiter = items[-1]
    assert loiter.command == MAV_CMD_NAV_LOITER_UNLIM and loiter.frame == 6
    assert (loiter.x, loiter.y) == (nav[-1].x, nav[-1].y) and loiter.param3 == 10_000.0
    # Commanded speeds are the plan's segment speeds (length / time), within the threshold.
    segment = [w.speed_m_s for w in conversion.waypoints[1:]]
    assert all(min(abs(it.param2 - s) for s in segment if s) < 1e-2 for it in speed)
    vmin, vmax = (fig7_plan.scenario.vehicle.speed_min_km_s * 1000,
                  fig7_plan.scenario.vehicle.speed_max_km_s * 1000)  # fmt: skip
    assert all(vmin - 1 <= it.param2 <= vmax + 1 for it in speed)
    # Positions: the waypoints' own geodetic coordinates, rounded to 1e-7 deg.
    geo = local_to_geodetic(
        fig7_plan.scenario.origin, polyline[:, 0] / 1000.0, polyline[:, 1] / 1000.0
    )
    assert np.max(np.abs(np.array([it.x for it in nav]) - geo.lat_deg * 1e7)) <= 0.5
    # The waypoint polyline is scored by the reference evaluator next to the track.
    assert conversion.waypoint_metrics.detection_probability < 1e-6
    assert conversion.waypoint_metrics.path_length_km == pytest.approx(
        conversion.track_metrics.path_length_km, rel=0.01
    )


def _arc(radius_km: float, speed_km_s: float, turn_deg: float) -> TrackSamples:
    """A turn of ``turn_deg`` on a circle of ``radius_km`` flown at ``speed_km_s``, 1 s samples."""
    rate = speed_km_s / radius_km
    t = np.arange(0.0, math.radians(turn_deg) / rate + 1e-9, 1.0)
    angle = rate * t
    return TrackSamples(
        t, radius_km * np.sin(angle), radius_km * (1 - np.cos(angle)),
        speed_km_s * np.cos(angle), speed_km_s * np.sin(angle),
    )  # fmt: skip


def test_turns_are_cut_finely_enough_for_an_l1_autopilot() -> None:
    """A 5 km-radius arc at 200 m/s: 100 m Douglas-Peucker corners of 14-16 degrees.

    Worked by hand: L1 = 0.75 * 17 s * 200 m/s / pi = 811.7 m, so a kept vertex may turn by
    0.7 * 811.7 / 5000 = 0.1136 rad (6.51 deg); the arc's 120 degrees need at least 19 of them.
    """
    arc = _arc(5.0, 0.2, 120.0)
    coarse = decimate_leg(arc, 100.0)
    xy = np.column_stack([arc.north_km, arc.east_km])

    def turns_deg(kept: list[int]) -> np.ndarray:
        heading = np.unwrap(np.arctan2(*np.diff(xy[kept], axis=0).T[::-1]))
        out: np.ndarray = np.degrees(np.abs(np.diff(heading)))
        return out

    assert turns_deg(coarse).max() > 14.0
    fine = densify_turns(arc, coarse, 5.0, 17.0)
    assert set(coarse) <= set(fine) and fine == sorted(set(fine))
    assert turns_deg(fine).max() <= math.degrees(0.7 * 811.7 / 5000.0) + 1e-3
    assert len(fine) - 1 >= 120.0 / 6.51
    # A straight flight keeps its two ends.
    straight = TrackSamples(
        np.arange(100.0), np.arange(100.0) * 0.2, np.zeros(100), np.full(100, 0.2), np.zeros(100)
    )
    assert densify_turns(straight, decimate_leg(straight, 100.0), 5.0, 17.0) == [0, 99]


def test_a_plan_with_a_failed_leg_is_refused(fig7_plan: MissionPlan) -> None:
    document = fig7_plan.to_document()
    broken = document.model_copy(
        update={"legs": [leg.model_copy(update={"status": "failed"}) for leg in document.legs]}
    )
    with pytest.raises(ConversionError, match=r"legs\[0\]\.status: got 'failed'"):
        convert_plan(broken)


def test_plan_json_reads_back(fig7_plan: MissionPlan) -> None:
    document = json.loads(json.dumps(fig7_plan.to_json()))
    track = read_plan(document).track()
    original = fig7_plan.samples
    np.testing.assert_allclose(track.north_km, original.north_km, atol=1e-12)
    np.testing.assert_allclose(track.velocity_east_km_s, original.velocity_east_km_s, atol=1e-12)
    with pytest.raises(ConversionError, match="legs"):
        read_plan({"scenario": document["scenario"], "legs": []})
    with pytest.raises(ConversionError, match="scenario: missing"):
        read_plan({"legs": []})


def test_wpl_export_loads_in_pymavlink(fig7_plan: MissionPlan, tmp_path: Path) -> None:
    conversion = convert_plan(fig7_plan)
    path = tmp_path / "fig7.waypoints"
    path.write_text(to_wpl(conversion.items))
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(conversion.items)
    for item in conversion.items:
        w = loader.wp(item.seq)
        assert (w.seq, w.frame, w.command, w.autocontinue) == (
            item.seq, item.frame, item.command, item.autocontinue,
        )  # fmt: skip
        assert w.x == pytest.approx(item.x / 1e7, abs=1e-7)
        assert w.y == pytest.approx(item.y / 1e7, abs=1e-7)
        assert w.z == pytest.approx(item.z, abs=1e-3)
        assert w.param2 == pytest.approx(item.param2, rel=1e-7)


def test_every_wpl_starts_with_a_home_row(fig7_plan: MissionPlan, tmp_path: Path) -> None:
    """QGC's loader takes row 0 as home: a PX4 mission (no home slot) gets one before it."""
    conversion = convert_plan(fig7_plan, ConversionOptions(profile="px4"))
    path = tmp_path / "fig7-px4.waypoints"
    path.write_text(export_text(fig7_plan.to_document(), conversion, "wpl"))
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(conversion.items) + 1
    home = loader.wp(0)
    origin = fig7_plan.scenario.origin
    assert (home.command, home.frame) == (MAV_CMD_NAV_WAYPOINT, 0)
    assert (home.x, home.y, home.z) == pytest.approx((origin.lat_deg, origin.lon_deg, origin.alt_m))
    assert [loader.wp(i + 1).command for i in range(len(conversion.items))] == [
        it.command for it in conversion.items
    ]


def test_qgc_plan_and_geojson(fig7_plan: MissionPlan) -> None:
    conversion = convert_plan(fig7_plan)
    plan = to_qgc_plan(conversion)
    # QGC's plan format, field for field (docs: File Formats / Plan).
    assert set(plan) == {"fileType", "geoFence", "groundStation", "mission", "rallyPoints",
                         "version"} and plan["version"] == 1  # fmt: skip
    mission = plan["mission"]
    assert set(mission) == {"cruiseSpeed", "firmwareType", "globalPlanAltitudeMode", "hoverSpeed",
                            "items", "plannedHomePosition", "vehicleType", "version"}  # fmt: skip
    assert plan["fileType"] == "Plan" and mission["firmwareType"] == 3 and mission["version"] == 2
    assert mission["globalPlanAltitudeMode"] == 1 and mission["vehicleType"] == 1
    assert mission["hoverSpeed"] == mission["cruiseSpeed"] > 200.0
    origin = fig7_plan.scenario.origin
    assert mission["plannedHomePosition"] == [origin.lat_deg, origin.lon_deg, origin.alt_m]
    assert len(mission["items"]) == len(conversion.items) - 1  # home kept apart
    for jump_id, item in enumerate(mission["items"], start=1):
        assert item["type"] == "SimpleItem" and item["doJumpId"] == jump_id
        assert len(item["params"]) == 7 and item["autoContinue"] is True
        if item["command"] == MAV_CMD_DO_CHANGE_SPEED:  # no position: no altitude fields
            assert item["frame"] == 2 and "Altitude" not in item and item["params"][4:] == [0] * 3
        else:  # QGC writes and tests frame 3 for relative altitude
            assert item["frame"] == 3 and item["AltitudeMode"] == 1
            assert item["AMSLAltAboveTerrain"] is None
            assert item["Altitude"] == item["params"][6] == 12_000.0
    # The zones the plan avoids as exclusion circles, and the rally point.
    circles = plan["geoFence"]["circles"]
    assert [c["inclusion"] for c in circles] == [False, False] and plan["geoFence"]["version"] == 2
    assert all(set(c) == {"circle", "inclusion", "version"} for c in circles)
    assert circles[0]["circle"]["radius"] == 40_000.0
    assert circles[0]["circle"]["center"] == pytest.approx([35.0, -117.0])
    assert len(plan["rallyPoints"]["points"]) == 1 and plan["rallyPoints"]["version"] == 2
    geojson = to_geojson(fig7_plan.to_document(), conversion)
    kinds = [f["properties"]["kind"] for f in geojson["features"]]
    assert kinds.count("radar") == kinds.count("engagement_zone") == 2
    zone = next(f for f in geojson["features"] if f["properties"]["kind"] == "engagement_zone")
    ring = np.array(zone["geometry"]["coordinates"][0])
    radar = fig7_plan.scenario.radars[0]
    n, e, _ = geodetic_to_local(fig7_plan.scenario.origin, ring[:, 1], ring[:, 0])
    np.testing.assert_allclose(np.hypot(n - radar.north_km, e - radar.east_km), 40.0, atol=0.01)
    track = next(f for f in geojson["features"] if f["properties"]["kind"] == "planned_track")
    assert len(track["geometry"]["coordinates"]) == fig7_plan.samples.t_s.size
    assert all(math.isfinite(c) for c in track["geometry"]["coordinates"][5])
    # RFC 7946: exterior rings counter-clockwise (checked by GEOS), heights above the ellipsoid.
    for feature in geojson["features"]:
        if feature["geometry"]["type"] == "Polygon":
            exterior = shapely.LinearRing(feature["geometry"]["coordinates"][0])
            assert shapely.is_ccw(exterior), feature["properties"]
    raised = fig7_plan.to_document()
    raised = raised.model_copy(
        update={"scenario": raised.scenario.model_copy(
            update={"origin": raised.scenario.origin.model_copy(update={"alt_m": 700.0})}
        )}
    )  # fmt: skip
    lifted = to_geojson(raised, convert_plan(raised))
    for kind in ("planned_track", "waypoint_route"):
        line = next(f for f in lifted["features"] if f["properties"]["kind"] == kind)
        assert {c[2] for c in line["geometry"]["coordinates"]} == {700.0 + 12_000.0}, kind


def test_kml_export_parses_as_kml_22(fig7_plan: MissionPlan) -> None:
    """Read back by fastkml, an independent KML 2.2 parser: every part where it belongs."""
    from fastkml import kml

    document = fig7_plan.to_document()
    conversion = convert_plan(fig7_plan)
    text = export_text(document, conversion, "kml").encode()
    parsed = kml.KML.from_string(text)  # type: ignore[arg-type]  # it takes bytes too
    container: Any = parsed.features[0]
    assert len(parsed.features) == 1 and type(container).__name__ == "Document"
    placemarks: dict[str, Any] = {str(p.name): p for p in container.features}
    track = placemarks["planned track"].geometry
    assert len(track.coords) == fig7_plan.samples.t_s.size
    lon, lat, alt = track.coords[0]
    origin = fig7_plan.scenario.origin
    n, e, _ = geodetic_to_local(origin, lat, lon)
    assert math.hypot(float(n) + 50.0, float(e) + 50.0) < 1e-3  # the base, (-50, -50) km
    assert alt == origin.alt_m + 12_000.0
    route = next(p for name, p in placemarks.items() if name.startswith("waypoint route"))
    assert len(route.geometry.coords) == len(conversion.waypoints)
    assert {"B", "T", "R1", "R2"} <= set(placemarks)
    zone = placemarks["R1 engagement zone (40 km)"].geometry
    ring = np.array(zone.exterior.coords)
    n, e, _ = geodetic_to_local(origin, ring[:, 1], ring[:, 0])
    np.testing.assert_allclose(np.hypot(n, e), 40.0, atol=0.01)
    assert shapely.is_ccw(shapely.LinearRing(ring[:, :2]))


def test_conversion_options_name_the_field_the_value_and_what_was_expected() -> None:
    cases: list[tuple[dict[str, Any], str]] = [
        ({"profile": "inav"}, "profile: got 'inav', expected one of ['ardupilot', 'px4']"),
        ({"tolerance_m": 0.0}, "tolerance_m: got 0.0, expected a positive distance"),
        ({"l1_period_s": -17.0}, "l1_period_s: got -17.0, expected a positive period"),
        ({"speed_change_threshold_m_s": 0.0}, "speed_change_threshold_m_s: got 0.0"),
    ]
    for fields, message in cases:
        with pytest.raises(ValueError) as raised:
            ConversionOptions(**fields)
        assert message in str(raised.value), (fields, str(raised.value))
