"""Mission files: QGC WPL 110 text, QGroundControl ``.plan`` JSON, GeoJSON and KML of the plan."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from typing import Any, Literal

import numpy as np
import simplekml

from planner.document import PlanDocument
from planner.geodesy import local_to_geodetic
from planner.scenario import Origin, Radar
from service.mavlink.conversion import MissionConversion
from service.mavlink.dialect import mavlink
from service.mavlink.items import BASE_FRAMES, MAV_CMD_NAV_WAYPOINT, MissionItem

ExportFormat = Literal["wpl", "plan", "geojson", "kml"]
EXPORT_FORMATS: tuple[ExportFormat, ...] = ("wpl", "plan", "geojson", "kml")
#: QGroundControl's firmware codes are MAV_AUTOPILOT values.
_QGC_FIRMWARE = {"ardupilot": mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, "px4": mavlink.MAV_AUTOPILOT_PX4}
_CIRCLE_VERTICES = 72


def _coordinates(item: MissionItem) -> tuple[float, float]:
    if item.is_global:
        return item.x / 1e7, item.y / 1e7
    return float(item.x), float(item.y)


def to_wpl(items: list[MissionItem], home: tuple[float, float, float] | None = None) -> str:
    """QGC WPL 110 text (what MAVProxy and pymavlink's ``MAVWPLoader`` read).

    Each line: seq, current, frame, command, param1-4, x, y, z, autocontinue (tab separated),
    x/y in degrees for global frames. The first row is home, as QGroundControl's loader takes
    it: a mission without a home slot (PX4's) gets ``home`` (lat, lon, AMSL m) as row 0 and its
    items renumbered after it.
    """
    if home is not None and not (items and items[0].seq == 0 and _is_home_slot(items[0])):
        lat, lon, alt = home
        slot = MissionItem(0, mavlink.MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0,
                           0.0, 0.0, round(lat * 1e7), round(lon * 1e7), alt)  # fmt: skip
        items = [slot] + [replace(it, seq=it.seq + 1) for it in items]
    lines = ["QGC WPL 110"]
    for it in items:
        lat, lon = _coordinates(it)
        fields = [
            str(it.seq), str(it.current), str(it.frame), str(it.command),
            *(f"{v:.8g}" for v in (it.param1, it.param2, it.param3, it.param4)),
            f"{lat:.7f}", f"{lon:.7f}", f"{it.z:.3f}", str(it.autocontinue),
        ]  # fmt: skip
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


def _is_home_slot(item: MissionItem) -> bool:
    return item.command == MAV_CMD_NAV_WAYPOINT and item.frame == mavlink.MAV_FRAME_GLOBAL


#: What QGroundControl writes for every item that has a position (PlanManager's SimpleItem).
_QGC_RELATIVE_ALTITUDE = 1  # AltitudeMode / globalPlanAltitudeMode: relative to home


def _qgc_item(item: MissionItem, jump_id: int) -> dict[str, Any]:
    """Return one ``SimpleItem`` as QGC saves it.

    Coordinate items in the non-INT frame with their altitude fields; commands without a
    position in MAV_FRAME_MISSION with no altitude fields.
    """
    if not item.is_global:
        return {
            "autoContinue": bool(item.autocontinue), "command": item.command,
            "doJumpId": jump_id, "frame": mavlink.MAV_FRAME_MISSION,
            "params": [item.param1, item.param2, item.param3, item.param4, 0, 0, 0],
            "type": "SimpleItem",
        }  # fmt: skip
    lat, lon = _coordinates(item)
    return {
        "AMSLAltAboveTerrain": None, "Altitude": item.z, "AltitudeMode": _QGC_RELATIVE_ALTITUDE,
        "autoContinue": bool(item.autocontinue), "command": item.command, "doJumpId": jump_id,
        "frame": BASE_FRAMES.get(item.frame, item.frame),
        "params": [item.param1, item.param2, item.param3, item.param4, lat, lon, item.z],
        "type": "SimpleItem",
    }  # fmt: skip


def to_qgc_plan(conversion: MissionConversion) -> dict[str, Any]:
    """QGroundControl ``.plan`` document, field for field as QGC writes it.

    The mission (home goes to ``plannedHomePosition`` as [lat, lon, AMSL m], not an item), the
    avoided zones as exclusion circles in ``geoFence`` and the rally point in ``rallyPoints``
    (QGC's plan format, https://docs.qgroundcontrol.com/master/en/qgc-dev-guide/file_formats/
    plan.html). A fixed wing has no hover speed; QGC still writes one, so it is the cruise speed.
    """
    items = conversion.items
    profile = conversion.options.profile
    if profile == "ardupilot":
        items = items[1:]  # seq 0 is ArduPilot's home slot; QGC keeps home separately
    speeds = [w.speed_m_s for w in conversion.waypoints if w.speed_m_s]
    cruise = float(np.median(speeds)) if speeds else 0.0
    lat, lon, alt_m = conversion.home
    fence = conversion.geofence
    circles = [
        {"circle": {"center": [it.lat_deg, it.lon_deg], "radius": it.param1},
         "inclusion": False, "version": 1}
        for it in (fence.fence_items if fence else [])
    ]  # fmt: skip
    rally = [[it.lat_deg, it.lon_deg, it.z] for it in (fence.rally_items if fence else [])]
    return {
        "fileType": "Plan",
        "geoFence": {"circles": circles, "polygons": [], "version": 2},
        "groundStation": "lowobs",
        "mission": {
            "cruiseSpeed": cruise,
            "firmwareType": _QGC_FIRMWARE[profile],
            "globalPlanAltitudeMode": _QGC_RELATIVE_ALTITUDE,
            "hoverSpeed": cruise,
            "items": [_qgc_item(it, i + 1) for i, it in enumerate(items)],
            "plannedHomePosition": [lat, lon, alt_m],
            "vehicleType": mavlink.MAV_TYPE_FIXED_WING,
            "version": 2,
        },
        "rallyPoints": {"points": rally, "version": 2},
        "version": 1,
    }


def to_geojson(plan: PlanDocument, conversion: MissionConversion) -> dict[str, Any]:
    """GeoJSON FeatureCollection: planned track, waypoint route, radars and engagement circles.

    Coordinates are [lon, lat, alt_m] in RFC 7946's order and meaning: the altitude is the height
    above the WGS84 ellipsoid (the origin's height plus the flight's above it), and polygon rings
    run counter-clockwise (RFC 7946 3.1.6).
    """
    scenario = plan.scenario
    origin = scenario.origin
    altitude_m = origin.ellipsoid_height_m + scenario.vehicle.altitude_km * 1000.0
    samples = plan.track()
    track = local_to_geodetic(origin, samples.north_km, samples.east_km, 0.0)
    features: list[dict[str, Any]] = [
        {
            "type": "Feature",
            "properties": {"kind": "planned_track", "name": scenario.name},
            "geometry": {
                "type": "LineString",
                "coordinates": [
                    [round(float(lo), 7), round(float(la), 7), altitude_m]
                    for la, lo in zip(track.lat_deg, track.lon_deg, strict=True)
                ],
            },
        },
        {
            "type": "Feature",
            "properties": {
                "kind": "waypoint_route",
                "profile": conversion.options.profile,
                "tolerance_m": conversion.options.tolerance_m,
                "max_deviation_m": conversion.max_deviation_m,
            },
            "geometry": {
                "type": "LineString",
                "coordinates": [
                    [it.y / 1e7, it.x / 1e7, origin.ellipsoid_height_m + it.z]  # z: above home
                    for it in conversion.items
                    if it.command == MAV_CMD_NAV_WAYPOINT
                    and it.is_global
                    and not (conversion.options.profile == "ardupilot" and it.seq == 0)
                ],
            },
        },
    ]
    for radar in scenario.radars:
        features += _radar_features(origin, radar)
    return {"type": "FeatureCollection", "features": features}


def _radar_features(origin: Origin, radar: Radar) -> list[dict[str, Any]]:
    """Return a radar as GeoJSON: its position and its engagement zone's circle."""
    features: list[dict[str, Any]] = []
    centre = local_to_geodetic(origin, radar.north_km, radar.east_km, 0.0)
    features.append(
        {
            "type": "Feature",
            "properties": {"kind": "radar", "name": radar.name},
            "geometry": {
                "type": "Point",
                "coordinates": [float(centre.lon_deg), float(centre.lat_deg)],
            },
        }
    )
    features.append(
        {
            "type": "Feature",
            "properties": {
                "kind": "engagement_zone",
                "name": radar.name,
                "radius_km": radar.engagement_radius_km,
            },
            "geometry": {
                "type": "Polygon",
                # Counter-clockwise, as RFC 7946 wants exterior rings.
                "coordinates": [[list(vertex) for vertex in _zone_ring(origin, radar)]],
            },
        }
    )
    return features


def _zone_ring(origin: Origin, radar: Radar) -> list[tuple[float, float]]:
    """Return the engagement zone's circle as (lon, lat), counter-clockwise (RFC 7946, KML)."""
    angles = np.linspace(0.0, 2 * math.pi, _CIRCLE_VERTICES + 1)
    ring = local_to_geodetic(
        origin,
        radar.north_km + radar.engagement_radius_km * np.sin(angles),
        radar.east_km + radar.engagement_radius_km * np.cos(angles),
        0.0,
    )
    return [
        (round(float(lo), 7), round(float(la), 7))
        for la, lo in zip(ring.lat_deg, ring.lon_deg, strict=True)
    ]


def to_kml(plan: PlanDocument, conversion: MissionConversion) -> str:
    """Return KML 2.2 (Google Earth, ATAK) of the plan.

    The planned track and the waypoint route at their altitude above sea level, the route's
    points, the radars and their engagement zones on the ground.
    """
    scenario = plan.scenario
    origin = scenario.origin
    altitude_m = origin.alt_m + scenario.vehicle.altitude_km * 1000.0  # KML "absolute": AMSL
    doc = simplekml.Kml(name=f"lowobs {scenario.name}")
    samples = plan.track()
    track = local_to_geodetic(origin, samples.north_km, samples.east_km, 0.0)
    line = doc.newlinestring(
        name="planned track",
        coords=[
            (round(float(lo), 7), round(float(la), 7), altitude_m)
            for la, lo in zip(track.lat_deg, track.lon_deg, strict=True)
        ],
    )
    line.altitudemode = simplekml.AltitudeMode.absolute
    line.style.linestyle.color, line.style.linestyle.width = simplekml.Color.green, 3
    navs = [
        it for it in conversion.items
        if it.command == MAV_CMD_NAV_WAYPOINT and it.is_global and not _is_home_slot(it)
    ]  # fmt: skip
    route = doc.newlinestring(
        name=f"waypoint route ({conversion.options.profile}, {len(navs)} waypoints)",
        coords=[(it.lon_deg, it.lat_deg, origin.alt_m + it.z) for it in navs],
    )
    route.altitudemode = simplekml.AltitudeMode.absolute
    route.style.linestyle.color = simplekml.Color.white
    for waypoint in conversion.waypoints:
        if waypoint.route_point is None:
            continue
        at = local_to_geodetic(origin, waypoint.north_km, waypoint.east_km, 0.0)
        where = [(float(at.lon_deg), float(at.lat_deg), altitude_m)]
        point = doc.newpoint(name=waypoint.route_point, coords=where)
        point.altitudemode = simplekml.AltitudeMode.absolute
    for radar in scenario.radars:
        centre = local_to_geodetic(origin, radar.north_km, radar.east_km, 0.0)
        doc.newpoint(name=radar.name or "radar",
                     coords=[(float(centre.lon_deg), float(centre.lat_deg))])  # fmt: skip
        zone = doc.newpolygon(
            name=f"{radar.name} engagement zone ({radar.engagement_radius_km:g} km)",
            outerboundaryis=_zone_ring(origin, radar),
        )
        zone.style.polystyle.color = simplekml.Color.changealphaint(70, simplekml.Color.red)
        zone.style.linestyle.color = simplekml.Color.red
    return str(doc.kml())


def export_text(plan: PlanDocument, conversion: MissionConversion, fmt: ExportFormat) -> str:
    """Return the file contents of one export format."""
    if fmt == "wpl":
        return to_wpl(conversion.items, conversion.home)
    if fmt == "plan":
        return json.dumps(to_qgc_plan(conversion), indent=2)
    if fmt == "geojson":
        return json.dumps(to_geojson(plan, conversion))
    if fmt == "kml":
        return to_kml(plan, conversion)
    raise ValueError(f"format: got {fmt!r}, expected one of {list(EXPORT_FORMATS)}")
