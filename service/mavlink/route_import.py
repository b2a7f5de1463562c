"""Routes drawn elsewhere, into a scenario: QGroundControl ``.plan``, QGC WPL 110 and KML.

An operator who already has a route (flown before, drawn in QGroundControl or Google Earth) gives
lowobs its points; the radars, the vehicle and the solver come from a base scenario. Which items
are points of the route is the dialect's to say: a ``MAV_CMD_NAV_*`` command that
``has_location`` (pymavlink's MAV_CMD table, as ``mavwp`` uses it). NAV_TAKEOFF becomes
``ends.takeoff``, a final NAV_RETURN_TO_LAUNCH ``ends.finish = "return"``, a final loiter's
radius ``ends.loiter_radius_km``. WPL text is read by pymavlink's own ``MAVWPLoader``, KML by
fastkml.

The imported route keeps its place on the Earth and so do the base's radars (in latitude and
longitude): the scenario's origin becomes the file's home (else its first point), and each radar
is re-expressed about it.
"""

from __future__ import annotations

import json
import statistics
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import ValidationError

from planner.geodesy import geodetic_to_local, local_to_geodetic
from planner.scenario import Origin, Scenario
from service.mavlink.dialect import mavlink

__all__ = [
    "IMPORT_FORMATS", "ImportedRoute", "RouteImportError", "import_scenario", "read_route",
    "scenario_from_route",
]  # fmt: skip

ImportFormat = Literal["plan", "wpl", "kml"]
IMPORT_FORMATS: tuple[ImportFormat, ...] = ("plan", "wpl", "kml")
#: File name endings and what they hold.
_SUFFIXES: dict[str, ImportFormat] = {
    ".plan": "plan", ".waypoints": "wpl", ".txt": "wpl", ".wpl": "wpl", ".kml": "kml",
}  # fmt: skip
_MAV_CMD = mavlink.enums["MAV_CMD"]
_LOITERS = {
    mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_CMD_NAV_LOITER_TURNS,
    mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_LOITER_TO_ALT,
}  # fmt: skip
_ALTITUDE_ABOVE_HOME = {
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
}
_ALTITUDE_AMSL = {mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT}
#: Consecutive points closer than this are one point (a waypoint on top of home, say).
_SAME_POINT_M = 10.0


class RouteImportError(ValueError):
    """A file that holds no route lowobs can take, naming what was found and what was expected."""


@dataclass
class ImportedRoute:
    """The points of a route read from a file, in WGS-84.

    Attributes
    ----------
    points
        (name, lat deg, lon deg) in flying order.
    home
        (lat deg, lon deg, AMSL m) where the file gives one (``.plan``'s planned home, WPL row 0).
    altitudes_above_home_m
        The altitude of each navigation item that states one above home.
    takeoff, finish, loiter_radius_m
        What the file says about the ends (None: it says nothing, the base's hold).
    notes
        What was read and what was left out, for the operator.
    """

    points: list[tuple[str, float, float]]
    home: tuple[float, float, float] | None = None
    altitudes_above_home_m: list[float] = field(default_factory=list)
    takeoff: bool | None = None
    finish: Literal["loiter", "return"] | None = None
    loiter_radius_m: float | None = None
    notes: list[str] = field(default_factory=list)


def format_of(path: str | Path) -> ImportFormat:
    """Return the format a file name says (.plan; .waypoints, .txt, .wpl; .kml)."""
    suffix = Path(path).suffix.lower()
    if suffix not in _SUFFIXES:
        raise RouteImportError(
            f"file: got {str(path)!r}, expected a name ending in one of {sorted(_SUFFIXES)} "
            "(or give the format)"
        )
    return _SUFFIXES[suffix]


def _is_route_point(command: int) -> bool:
    entry = _MAV_CMD.get(command)
    return (
        entry is not None
        and entry.name.startswith("MAV_CMD_NAV_")
        and getattr(entry, "has_location", True)
        and command != mavlink.MAV_CMD_NAV_TAKEOFF
    )


def _command_name(command: int) -> str:
    entry = _MAV_CMD.get(command)
    return entry.name if entry is not None else str(command)


@dataclass(frozen=True)
class _Item:
    """A mission item as both file formats hold it (x, y in degrees)."""

    command: int
    frame: int
    params: tuple[float, float, float, float]
    lat_deg: float
    lon_deg: float
    alt_m: float


def _route_of_items(
    items: list[_Item], home: tuple[float, float, float] | None, source: str
) -> ImportedRoute:
    route = ImportedRoute(points=[], home=home, takeoff=False)  # a mission says, either way
    skipped: dict[str, int] = {}
    last_nav: _Item | None = None
    for item in items:
        if item.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            route.takeoff = True
        elif item.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            route.finish = "return"
            break  # nothing after RTL is flown
        elif _is_route_point(item.command) and (item.lat_deg, item.lon_deg) != (0.0, 0.0):
            route.points.append((f"W{len(route.points) + 1}", item.lat_deg, item.lon_deg))
            last_nav = item
            if item.frame in _ALTITUDE_ABOVE_HOME:
                route.altitudes_above_home_m.append(item.alt_m)
            elif item.frame in _ALTITUDE_AMSL and home is not None:
                route.altitudes_above_home_m.append(item.alt_m - home[2])
        else:
            name = _command_name(item.command)
            skipped[name] = skipped.get(name, 0) + 1
    if route.finish is None and last_nav is not None and last_nav.command in _LOITERS:
        route.finish = "loiter"
        radius_m = abs(last_nav.params[2])
        route.loiter_radius_m = radius_m if radius_m > 0 else None
    route.notes.append(f"{source}: {len(route.points)} route points from {len(items)} items")
    if skipped:
        listed = ", ".join(f"{n} x{k}" for n, k in sorted(skipped.items()))
        route.notes.append(f"left out (not points of the route): {listed}")
    return route


def _read_plan(text: str) -> ImportedRoute:
    try:
        document = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RouteImportError(f"file: not JSON ({exc}), expected a QGroundControl .plan") from exc
    if not isinstance(document, dict) or document.get("fileType") != "Plan":
        raise RouteImportError(
            f"fileType: got {document.get('fileType') if isinstance(document, dict) else None!r}, "
            "expected 'Plan' (a QGroundControl .plan)"
        )
    mission = document.get("mission") or {}
    home_field = mission.get("plannedHomePosition")
    home = (
        (float(home_field[0]), float(home_field[1]), float(home_field[2])) if home_field else None
    )
    items: list[_Item] = []
    for i, raw in enumerate(mission.get("items", [])):
        kind = raw.get("type")
        if kind != "SimpleItem":
            raise RouteImportError(
                f"mission.items[{i}].type: got {kind!r} ({raw.get('complexItemType', '')}), "
                "expected 'SimpleItem': survey and other complex items have no fixed route; "
                "save the mission from QGroundControl as waypoints"
            )
        params = [float(p) if p is not None else 0.0 for p in raw.get("params", [0.0] * 7)]
        items.append(
            _Item(int(raw["command"]), int(raw.get("frame", 3)), (params[0], params[1],
                  params[2], params[3]), params[4], params[5], params[6])
        )  # fmt: skip
    route = _route_of_items(items, home, "QGroundControl .plan")
    circles = (document.get("geoFence") or {}).get("circles") or []
    if circles:
        route.notes.append(
            f"{len(circles)} geofence circle(s) left out: a fence is not a radar (the radars "
            "come from the base scenario)"
        )
    return route


def _read_wpl(text: str) -> ImportedRoute:
    from pymavlink import mavwp

    # MAVWPLoader reads files only; the text goes through a temporary one.
    with tempfile.NamedTemporaryFile("w", suffix=".waypoints", encoding="utf-8") as file:
        file.write(text)
        file.flush()
        loader = mavwp.MAVWPLoader()
        try:
            loader.load(file.name)
        except (mavwp.MAVWPError, ValueError) as exc:
            raise RouteImportError(f"file: {exc}; expected QGC WPL 110 text") from exc
    rows = [loader.wp(i) for i in range(loader.count())]
    if not rows:
        raise RouteImportError("file: got a WPL file with no rows, expected a home row and items")
    first = rows[0]
    # Row 0 is home in every QGC WPL 110 file QGroundControl and MAVProxy write.
    home = (float(first.x), float(first.y), float(first.z))
    items = [
        _Item(int(r.command), int(r.frame), (r.param1, r.param2, r.param3, r.param4),
              float(r.x), float(r.y), float(r.z))
        for r in rows[1:]
    ]  # fmt: skip
    return _route_of_items(items, home, "QGC WPL 110")


def _line_strings(feature: Any, found: list[tuple[str, Any]]) -> None:
    for child in getattr(feature, "features", None) or []:
        _line_strings(child, found)
    geometry = getattr(feature, "geometry", None)
    if geometry is not None and type(geometry).__name__ == "LineString":
        found.append((str(getattr(feature, "name", "") or ""), geometry))


def _read_kml(text: str, placemark: str | None) -> ImportedRoute:
    from fastkml import kml

    try:
        document = kml.KML.from_string(text.encode("utf-8"))  # type: ignore[arg-type]
    except Exception as exc:  # fastkml raises lxml's and its own errors alike
        raise RouteImportError(f"file: not KML ({exc})") from exc
    lines: list[tuple[str, Any]] = []
    for feature in document.features:
        _line_strings(feature, lines)
    names = [name for name, _ in lines]
    if placemark is not None:
        chosen = [line for line in lines if line[0] == placemark]
        if not chosen:
            raise RouteImportError(
                f"placemark: got {placemark!r}, expected one of the file's paths {names}"
            )
    elif len(lines) == 1:
        chosen = lines
    else:
        # lowobs's own export names its route "waypoint route ..."; else the one path there is.
        chosen = [line for line in lines if line[0].startswith("waypoint route")]
        if len(chosen) != 1:
            raise RouteImportError(
                f"file: got {len(lines)} paths (LineString placemarks) {names}, expected one, "
                "or a placemark named to choose"
            )
    name, geometry = chosen[0]
    route = ImportedRoute(
        points=[(f"W{i + 1}", float(c[1]), float(c[0])) for i, c in enumerate(geometry.coords)]
    )
    route.notes.append(f"KML: {len(route.points)} route points from path {name!r}")
    return route


def read_route(text: str, fmt: ImportFormat, placemark: str | None = None) -> ImportedRoute:
    """Read the route a ``.plan``, WPL or KML file holds.

    Parameters
    ----------
    text
        The file's text.
    fmt
        ``plan``, ``wpl`` or ``kml``.
    placemark
        KML only: the name of the path to take when the file holds several.

    Raises
    ------
    RouteImportError
        Naming what the file held and what was expected.
    """
    if fmt == "plan":
        return _read_plan(text)
    if fmt == "wpl":
        return _read_wpl(text)
    if fmt == "kml":
        return _read_kml(text, placemark)
    raise RouteImportError(f"format: got {fmt!r}, expected one of {list(IMPORT_FORMATS)}")


def _far_m(a: tuple[float, float], b: tuple[float, float], origin: Origin) -> bool:
    n, e, _ = geodetic_to_local(origin, [a[0], b[0]], [a[1], b[1]])
    return float(((n[0] - n[1]) ** 2 + (e[0] - e[1]) ** 2) ** 0.5) * 1000.0 > _SAME_POINT_M


def scenario_from_route(base: Scenario, route: ImportedRoute, name: str | None = None) -> Scenario:
    """Return ``base`` flying ``route``: its radars, vehicle and solver, the file's points and ends.

    The route starts at the file's home (where the aircraft is) unless its first point is there
    already; the origin is that first point, with the home's AMSL altitude where the file gives
    it. Each radar keeps its place on the Earth. The flight altitude is the median of the
    file's altitudes above home, where it states any. A radar's ``up_km`` stays its height above
    the home, not its AMSL height: radars stand on the ground about the route, and a base made
    at sea level would otherwise put them under the hills of a home 700 m up.

    Raises
    ------
    RouteImportError
        For fewer than two distinct points, or a scenario the points make invalid (the message
        names the field).
    """
    points = list(route.points)
    if route.home is not None:
        home_point = ("H", route.home[0], route.home[1])
        if not points or _far_m(home_point[1:], points[0][1:], base.origin):
            points.insert(0, home_point)
    deduplicated = points[:1]
    for point in points[1:]:
        if _far_m(deduplicated[-1][1:], point[1:], base.origin):
            deduplicated.append(point)
    if len(deduplicated) < 2:
        raise RouteImportError(
            f"route: got {len(deduplicated)} distinct point(s), expected at least 2"
        )
    alt_m = route.home[2] if route.home is not None else base.origin.alt_m
    origin = base.origin.model_copy(
        update={"lat_deg": deduplicated[0][1], "lon_deg": deduplicated[0][2], "alt_m": alt_m}
    )
    document = base.model_dump(mode="json")
    document["name"] = name or f"{base.name} on an imported route"
    document["origin"] = origin.model_dump(mode="json")
    north, east, _ = geodetic_to_local(
        origin, [p[1] for p in deduplicated], [p[2] for p in deduplicated]
    )
    document["route"] = [
        {"name": p[0], "north_km": round(float(n), 6), "east_km": round(float(e), 6)}
        for p, n, e in zip(deduplicated, north, east, strict=True)
    ]
    radars = document["radars"]
    if radars:
        at = local_to_geodetic(
            base.origin, [r["north_km"] for r in radars], [r["east_km"] for r in radars]
        )
        rn, re_, _ = geodetic_to_local(origin, at.lat_deg, at.lon_deg)
        for radar, n, e in zip(radars, rn, re_, strict=True):
            radar["north_km"], radar["east_km"] = round(float(n), 6), round(float(e), 6)
    if route.altitudes_above_home_m and (altitude_m := statistics.median(
        route.altitudes_above_home_m
    )) > 0:  # fmt: skip
        document["vehicle"]["altitude_km"] = altitude_m / 1000.0
    document["vehicle"]["initial_heading_deg"] = None  # the base's heading is for its route
    ends = document["ends"]
    if route.takeoff is not None:
        ends["takeoff"] = route.takeoff
    if route.finish is not None:
        ends["finish"] = route.finish
    if route.loiter_radius_m is not None:
        ends["loiter_radius_km"] = route.loiter_radius_m / 1000.0
    try:
        return Scenario.model_validate(document)
    except ValidationError as exc:
        raise RouteImportError(f"scenario from the imported route: {exc}") from exc


#: A radar this far from every route point is named in the notes: likely the wrong base.
_FAR_RADAR_KM = 100.0


def import_scenario(
    text: str,
    fmt: ImportFormat,
    base: Scenario,
    name: str | None = None,
    placemark: str | None = None,
) -> tuple[Scenario, list[str]]:
    """Read a route file and return the scenario flying it over ``base``, with the notes.

    The notes say what was read, what was left out, and which of the base's radars lie more
    than 100 km from every point of the route (a base scenario for another place, most likely).
    """
    route = read_route(text, fmt, placemark)
    scenario = scenario_from_route(base, route, name)
    notes = list(route.notes)
    for radar in scenario.radars:
        nearest_km = min(
            float(((radar.north_km - p.north_km) ** 2 + (radar.east_km - p.east_km) ** 2) ** 0.5)
            for p in scenario.route
        )
        if nearest_km > _FAR_RADAR_KM:
            notes.append(
                f"radar {radar.name or '?'} is {nearest_km:.0f} km from the nearest route point: "
                f"is {base.name!r} the base scenario for this place?"
            )
    return scenario, notes
