"""Mission files: QGC WPL 110 text, QGroundControl ``.plan`` JSON, GeoJSON of track and radars."""

from __future__ import annotations

import json
import math
from typing import Any, Literal

import numpy as np

from planner.document import PlanDocument
from planner.scenario import Origin, Radar
from service.mavlink.conversion import MissionConversion
from service.mavlink.dialect import mavlink
from service.mavlink.geodesy import local_to_geodetic
from service.mavlink.items import MAV_CMD_NAV_WAYPOINT, MissionItem

ExportFormat = Literal["wpl", "plan", "geojson"]
EXPORT_FORMATS: tuple[ExportFormat, ...] = ("wpl", "plan", "geojson")
#: QGroundControl's firmware codes are MAV_AUTOPILOT values.
_QGC_FIRMWARE = {"ardupilot": mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, "px4": mavlink.MAV_AUTOPILOT_PX4}
_CIRCLE_VERTICES = 72


def _coordinates(item: MissionItem) -> tuple[float, float]:
    if item.is_global:
        return item.x / 1e7, item.y / 1e7
    return float(item.x), float(item.y)


def to_wpl(items: list[MissionItem]) -> str:
    """QGC WPL 110 text (what MAVProxy and pymavlink's ``MAVWPLoader`` read).

    Each line: seq, current, frame, command, param1-4, x, y, z, autocontinue (tab separated),
    x/y in degrees for global frames.
    """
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


def to_qgc_plan(conversion: MissionConversion) -> dict[str, Any]:
    """QGroundControl ``.plan`` document (mission only; home goes to ``plannedHomePosition``)."""
    items = conversion.items
    profile = conversion.options.profile
    if profile == "ardupilot":
        items = items[1:]  # seq 0 is ArduPilot's home slot; QGC keeps home separately
    speeds = [w.speed_m_s for w in conversion.waypoints if w.speed_m_s]
    plan_items = []
    for i, it in enumerate(items):
        lat, lon = _coordinates(it)
        plan_items.append(
            {
                "type": "SimpleItem",
                "autoContinue": bool(it.autocontinue),
                "command": it.command,
                "doJumpId": i + 1,
                "frame": it.frame,
                "params": [it.param1, it.param2, it.param3, it.param4, lat, lon, it.z],
                "AMSLAltAboveTerrain": None,
                "Altitude": it.z,
                "AltitudeMode": 1,
            }
        )
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "lowobs",
        "mission": {
            "version": 2,
            "firmwareType": _QGC_FIRMWARE[profile],
            "vehicleType": mavlink.MAV_TYPE_FIXED_WING,
            "cruiseSpeed": float(np.median(speeds)) if speeds else 0.0,
            "hoverSpeed": 0.0,
            "plannedHomePosition": list(conversion.home),
            "items": plan_items,
        },
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
    }


def to_geojson(plan: PlanDocument, conversion: MissionConversion) -> dict[str, Any]:
    """GeoJSON FeatureCollection: planned track, waypoint route, radars and engagement circles.

    Coordinates are [lon, lat, alt_m] in RFC 7946's order and meaning: the altitude is the height
    above the WGS84 ellipsoid (the origin's height plus the flight's above it), and polygon rings
    run counter-clockwise (RFC 7946 3.1.6).
    """
    scenario = plan.scenario
    origin = scenario.origin
    altitude_m = origin.alt_m + scenario.vehicle.altitude_km * 1000.0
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
                    [it.y / 1e7, it.x / 1e7, origin.alt_m + it.z]  # items are above home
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
    angles = np.linspace(0.0, 2 * math.pi, _CIRCLE_VERTICES + 1)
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
    # Counter-clockwise in (east, north), as RFC 7946 wants exterior rings: north = sin, east = cos.
    ring = local_to_geodetic(
        origin,
        radar.north_km + radar.engagement_radius_km * np.sin(angles),
        radar.east_km + radar.engagement_radius_km * np.cos(angles),
        0.0,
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
                "coordinates": [
                    [
                        [round(float(lo), 7), round(float(la), 7)]
                        for la, lo in zip(ring.lat_deg, ring.lon_deg, strict=True)
                    ]
                ],
            },
        }
    )
    return features


def export_text(plan: PlanDocument, conversion: MissionConversion, fmt: ExportFormat) -> str:
    """Return the file contents of one export format."""
    if fmt == "wpl":
        return to_wpl(conversion.items)
    if fmt == "plan":
        return json.dumps(to_qgc_plan(conversion), indent=2)
    if fmt == "geojson":
        return json.dumps(to_geojson(plan, conversion))
    raise ValueError(f"format: got {fmt!r}, expected one of {list(EXPORT_FORMATS)}")
