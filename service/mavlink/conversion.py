"""Planned track -> MAVLink mission items (MISSION_ITEM_INT) for ArduPilot and PX4.

The planned legs are dense (1 s) samples of smooth curves; an autopilot flies straight segments
between waypoints. Waypoints are chosen by Douglas-Peucker decimation (shapely/GEOS) of each leg,
so every planned sample lies within ``tolerance_m`` of the segment that replaces it, and the leg
ends (the route's waypoints and targets) are always kept. Where the airspeed that flies the next
segment's planned ground speed (:mod:`service.mavlink.speeds`) differs from the commanded one by
more than the threshold, a DO_CHANGE_SPEED (airspeed) follows the waypoint the segment starts
from (autopilots run it when that waypoint is reached). The mission starts
with a take-off when the scenario asks for one and always ends in the planned loiter
(:mod:`planner.ends`), so the autopilot never reaches "mission complete" and its own return.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
import shapely
from pydantic import ValidationError

from planner.document import PlanDocument
from planner.ends import Loiter, flown_route
from planner.evaluation import FlightMetrics, score_track
from planner.geodesy import local_to_geodetic
from planner.scenario import Scenario, validation_problems
from planner.track import TrackSamples
from service.mavlink.geofence import Geofence, geofence
from service.mavlink.items import (
    ARDUPILOT_MAX_ACCEPTANCE_M,
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
    PROFILES,
    MissionItem,
    Profile,
)
from service.mavlink.speeds import (
    SPEED_TYPE_AIRSPEED,
    STILL_AIR,
    WHY_AIRSPEED,
    SpeedCommand,
    Wind,
    airspeed_for,
)
from service.mavlink.tracking import L1_PERIOD_S, l1_distance_m

if TYPE_CHECKING:
    from planner.mission import MissionPlan

MIN_ACCEPTANCE_M = 30.0
#: NAV_TAKEOFF param1 on a plane: the minimum pitch of the climb (deg).
TAKEOFF_PITCH_DEG = 15.0
#: Default speed-change threshold: this fraction of the plan's top speed, at least the floor.
SPEED_CHANGE_FRACTION = 0.02
SPEED_CHANGE_FLOOR_M_S = 0.5
#: A kept vertex turns by at most this fraction of L1 / R (:func:`densify_turns`).
TURN_CHORD_L1_FRACTION = 0.7
#: Nor is a segment shorter than this fraction of L1 halved (:func:`densify_turns`).
MIN_SPLIT_L1_FRACTION = 0.35
#: A leg starting farther than this (km) from the previous one's end is joined with a jump (a
#: re-planned leg whose exact join did not converge ends up to 50 m off the kept leg after it;
#: an exact one, at most 2 m: planner.joins.EXACT_JOIN_RADIUS_KM).
JOINT_GAP_KM = 0.005


@dataclass(frozen=True)
class ConversionOptions:
    """How a plan becomes mission items.

    Attributes
    ----------
    profile
        ``ardupilot`` (placeholder home at seq 0, nav items in GLOBAL_RELATIVE_ALT_INT) or ``px4``
        (no home item; DO_CHANGE_SPEED in MAV_FRAME_MISSION, which PX4 requires).
    tolerance_m
        Largest distance of a planned sample from the waypoint polyline.
    speed_change_threshold_m_s
        Smallest change of commanded airspeed that gets a DO_CHANGE_SPEED; None: 2 % of the
        plan's top speed, at least 0.5 m/s.
    wind
        The wind the airspeeds are computed for (the vehicle's estimate at upload).
    l1_period_s
        The autopilot's L1 period: how far ahead it turns onto the next segment, which sets
        how finely turns are cut into waypoints (:func:`densify_turns`).
    """

    profile: Profile = "ardupilot"
    tolerance_m: float = 100.0
    speed_change_threshold_m_s: float | None = None
    wind: Wind = STILL_AIR
    l1_period_s: float = L1_PERIOD_S

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"profile: got {self.profile!r}, expected one of {list(PROFILES)}")
        if not self.tolerance_m > 0:
            raise ValueError(f"tolerance_m: got {self.tolerance_m!r}, expected a positive distance")
        if not self.l1_period_s > 0:
            raise ValueError(f"l1_period_s: got {self.l1_period_s!r}, expected a positive period")
        if self.speed_change_threshold_m_s is not None and not self.speed_change_threshold_m_s > 0:
            raise ValueError(
                f"speed_change_threshold_m_s: got {self.speed_change_threshold_m_s!r}, "
                "expected a positive speed"
            )


class ConversionError(ValueError):
    """A plan that must not become a mission (e.g. a leg failed to converge)."""


def read_plan(document: object) -> PlanDocument:
    """Validate a plan document (what ``lowobs plan --json`` wrote).

    Raises
    ------
    ConversionError
        Naming each offending field, what was received and what was expected.
    """
    try:
        return PlanDocument.model_validate(document)
    except ValidationError as exc:
        problems = validation_problems(exc)
        raise ConversionError(f"plan document: {problems}") from exc


@dataclass(frozen=True)
class Waypoint:
    """A kept vertex of the decimated track, in the local frame."""

    north_km: float
    east_km: float
    t_s: float
    #: Planned mean speed over the segment that ends here (None for the first waypoint).
    speed_m_s: float | None
    acceptance_m: float
    #: The route point this waypoint is (base, waypoint, target, loiter), or None between them.
    route_point: str | None = None


def waypoint_seqs(items: list[MissionItem], profile: Profile) -> list[int]:
    """Return the seq of each waypoint's NAV_WAYPOINT, in order (not ArduPilot's home slot)."""
    return [
        it.seq for it in items
        if it.command == MAV_CMD_NAV_WAYPOINT and not (profile == "ardupilot" and it.seq == 0)
    ]  # fmt: skip


@dataclass
class MissionConversion:
    """The items for one profile, the waypoints behind them and how the polyline scores."""

    items: list[MissionItem]
    waypoints: list[Waypoint]
    options: ConversionOptions
    #: The plan converted (what the scores below are worked out from, when first read).
    plan: PlanDocument
    home: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))
    #: Every DO_CHANGE_SPEED: the airspeed commanded and the ground speed it is meant to give.
    speed_commands: list[SpeedCommand] = field(default_factory=list)
    #: The loiter the mission ends in.
    loiter: Loiter | None = None
    #: Exclusion circles and rally point for the vehicle's FENCE and RALLY missions.
    geofence: Geofence | None = None

    # The scores are worked out when read: a live splice reads none of them (fig9's pop-up
    # remainder, 304 items, side by side: converted in 0.054-0.056 s with them, 0.019-0.020 s).
    @cached_property
    def waypoint_metrics(self) -> FlightMetrics:
        """Reference-evaluated metrics of the waypoint polyline flown at the segment speeds."""
        return score_track(fly_waypoints(self.waypoints, self.waypoints[0].t_s), self.plan.scenario)

    @cached_property
    def track_metrics(self) -> FlightMetrics:
        """The same metrics of the optimised track, for comparison."""
        return score_track(self._planned_track, self.plan.scenario)

    @cached_property
    def max_deviation_m(self) -> float:
        """Largest distance (m) of any planned sample from the waypoint polyline."""
        return _max_deviation_m(self._planned_track, self.waypoints)

    @cached_property
    def _planned_track(self) -> TrackSamples:
        return self.plan.track()

    def route_point_items(self) -> dict[str, int]:
        """Return the NAV_WAYPOINT seq of each route point, by name (a leg runs between two)."""
        navs = waypoint_seqs(self.items, self.options.profile)
        return {w.route_point: seq for w, seq in zip(self.waypoints, navs, strict=True)
                if w.route_point is not None}  # fmt: skip

    def speed_notes(self) -> list[str]:
        """Return what was commanded and why (one line each, the reason first)."""
        reason = WHY_AIRSPEED[self.options.profile]
        return [reason] + [c.describe(self.options.wind) for c in self.speed_commands]


def decimate_leg(samples: TrackSamples, tolerance_m: float) -> list[int]:
    """Return the indices of the samples Douglas-Peucker keeps at ``tolerance_m``, ends included."""
    xy = np.column_stack([samples.north_km, samples.east_km]) * 1000.0
    simplified = shapely.simplify(shapely.LineString(xy), tolerance_m, preserve_topology=False)
    kept = np.asarray(simplified.coords)
    # GEOS returns a subset of the input vertices in order; map them back to sample indices.
    indices: list[int] = []
    start = 0
    for point in kept:
        offsets = np.hypot(*(xy[start:] - point).T)
        at = start + int(np.argmin(offsets))
        indices.append(at)
        start = at
    if indices[0] != 0:
        indices.insert(0, 0)
    if indices[-1] != len(xy) - 1:
        indices.append(len(xy) - 1)
    return indices


def densify_turns(
    samples: TrackSamples,
    indices: list[int],
    turn_radius_km: float,
    l1_period_s: float,
    unsplit: frozenset[int] = frozenset(),
) -> list[int]:
    """Add samples to ``indices`` until no kept vertex turns by more than an L1 autopilot follows.

    An autopilot turns onto the next segment over about its L1 distance (4 v at ArduPlane's
    defaults), so a vertex whose chords are long beside that is flown as a turn much tighter
    than the arc it stands for: fig9's 5 km-radius turns, cut by the 100 m tolerance alone into
    15-23 degree corners, were flown at 0.54 of the radius, bank-limited. A vertex may therefore
    turn by at most :data:`TURN_CHORD_L1_FRACTION` L1 / R at the planned speed there; the
    segments beside a vertex over that are halved (by sample index) until none is. Measured on
    the mock's L1 law over a 5 km arc: at that bound the flown turn is 0.85-0.87 of the radius
    at 150-250 m/s; tracking an arc's entry costs L1 guidance about that much whatever the
    spacing.
    """
    # The most a vertex at each sample may turn (rad), at the planned speed there (the L1
    # distance is linear in speed, so it is worked out once for every sample).
    limit_rad = (
        TURN_CHORD_L1_FRACTION
        * l1_distance_m(1.0, l1_period_s)
        * (samples.speed_km_s * 1000.0)
        / (1000.0 * turn_radius_km)
    )
    xy = np.column_stack([samples.north_km, samples.east_km])
    # A segment shorter than this (m) is not halved: on an arc of the minimum radius the bound
    # needs segments of TURN_CHORD_L1_FRACTION L1, so a turn that a shorter one still breaks is
    # a kink in the track (a kept leg joined up to 50 m off a re-planned one's end, where its
    # exact join failed), which halving only sharpens: at T2 of a fig9 re-plan it split down to
    # 1 s, a 14 degree corner.
    shortest_m = MIN_SPLIT_L1_FRACTION * l1_distance_m(1.0, l1_period_s) * samples.speed_km_s * 1e3
    kept = list(indices)
    while True:
        turns = np.abs(turn_angles_rad(xy[kept]))
        limit = limit_rad[kept]
        over = np.flatnonzero(turns > limit)
        splits = {
            (kept[j - 1] + kept[j]) // 2
            for k in over
            for j in (k, k + 1)
            if 0 < j < len(kept)
            and kept[j] - kept[j - 1] > 1
            and kept[j - 1] not in unsplit
            and 1000.0 * float(np.hypot(*(xy[kept[j]] - xy[kept[j - 1]]))) > shortest_m[kept[j - 1]]
        }
        if not splits:
            return kept
        kept = sorted(set(kept) | splits)


def acceptance_radius_m(turn_angle_rad: float, turn_radius_km: float, profile: Profile) -> float:
    """Return the acceptance radius for a waypoint where the track turns by ``turn_angle_rad``.

    A turn of angle dpsi on a circle of radius R starts R tan(dpsi / 2) before the vertex, so an
    autopilot that switches there joins the next segment without overshoot. Floored at 30 m and,
    for ArduPilot, capped at the 255 m its one-byte storage holds.
    """
    radius = turn_radius_km * 1000.0 * math.tan(min(abs(turn_angle_rad), math.pi * 0.99) / 2)
    radius = max(radius, MIN_ACCEPTANCE_M)
    if profile == "ardupilot":
        radius = min(radius, ARDUPILOT_MAX_ACCEPTANCE_M)
    return radius


def turn_angles_rad(points: np.ndarray) -> np.ndarray:
    """Return the signed turn at each vertex of the polyline ``points`` (0 at its two ends)."""
    seg = np.diff(points, axis=0)
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    turns = np.zeros(len(points))
    turns[1:-1] = np.angle(np.exp(1j * np.diff(heading)))
    return turns


def plan_waypoints(plan: PlanDocument, options: ConversionOptions) -> list[Waypoint]:
    """Decimate every leg of ``plan`` and attach segment speeds and acceptance radii.

    Each leg is decimated on its own (its ends, the route points, are waypoints); the turns are
    then densified over the whole flight, so that a route point's turn, from one leg's last
    segment onto the next one's first, is bounded like any other (per leg, it was not: a
    re-planned remainder's 6 s first leg to T1 was one 1.4 km segment into a 9.4 degree turn
    there, over the 8.1 degree bound, flown at 0.79 of the minimum radius).
    """
    route = flown_route(plan.scenario)
    radius_km = plan.scenario.vehicle.min_turn_radius_km
    legs = plan.leg_tracks()
    flight, firsts = TrackSamples.joined(legs)  # each leg's first sample's index in the flight
    vertices: set[int] = set()
    names_at: dict[int, str] = {0: route[0].name}
    # Where a leg starts off the previous one's end (a kept leg after a re-planned one whose
    # exact join failed: up to 50 m), the segment after the joint spreads that jump; halving it
    # only sharpens the kink.
    jumps: set[int] = set()
    for leg, (samples, first) in enumerate(zip(legs, firsts, strict=True)):
        vertices.update(first + i for i in decimate_leg(samples, options.tolerance_m))
        if leg and _joint_gap_km(legs[leg - 1], samples) > JOINT_GAP_KM:
            jumps.add(first)
        if leg + 1 < len(route):
            names_at[first + samples.t_s.size - 1] = route[leg + 1].name
    kept = densify_turns(flight, sorted(vertices), radius_km, options.l1_period_s, frozenset(jumps))
    chosen = [
        (float(flight.north_km[i]), float(flight.east_km[i]), float(flight.t_s[i])) for i in kept
    ]
    names = {k: names_at[i] for k, i in enumerate(kept) if i in names_at}
    points = np.array([(n, e) for n, e, _ in chosen])
    turns = turn_angles_rad(points)
    waypoints: list[Waypoint] = []
    for i, (n, e, t) in enumerate(chosen):
        speed = None
        if i:
            length_m = 1000.0 * math.dist(points[i - 1], points[i])
            speed = length_m / max(t - chosen[i - 1][2], 1e-9)
        acceptance = acceptance_radius_m(turns[i], radius_km, options.profile)
        waypoints.append(Waypoint(n, e, t, speed, acceptance, names.get(i)))
    return waypoints


def _joint_gap_km(before: TrackSamples, after: TrackSamples) -> float:
    """Return how far ``after`` starts from where ``before`` ends (km)."""
    return math.hypot(
        float(after.north_km[0] - before.north_km[-1]), float(after.east_km[0] - before.east_km[-1])
    )


def _max_deviation_m(samples: TrackSamples, waypoints: list[Waypoint]) -> float:
    line = shapely.LineString([(w.north_km * 1000.0, w.east_km * 1000.0) for w in waypoints])
    pts = shapely.points(samples.north_km * 1000.0, samples.east_km * 1000.0)
    return float(np.max(shapely.distance(line, pts)))


def fly_waypoints(waypoints: list[Waypoint], t0_s: float = 0.0) -> TrackSamples:
    """Fly the waypoint polyline at each segment's planned speed, sampled at 1 s or finer."""
    pieces: list[TrackSamples] = []
    t = t0_s
    for a, b in itertools.pairwise(waypoints):
        speed_km_s = (b.speed_m_s or 0.0) / 1000.0
        length_km = math.dist((a.north_km, a.east_km), (b.north_km, b.east_km))
        if length_km <= 0 or speed_km_s <= 0:
            continue
        duration = length_km / speed_km_s
        n_steps = max(math.ceil(duration), 1)
        frac = np.linspace(0.0, 1.0, n_steps + 1)
        vn = (b.north_km - a.north_km) / duration
        ve = (b.east_km - a.east_km) / duration
        pieces.append(
            TrackSamples(
                t + frac * duration,
                a.north_km + frac * (b.north_km - a.north_km),
                a.east_km + frac * (b.east_km - a.east_km),
                np.full(frac.size, vn),
                np.full(frac.size, ve),
            )
        )
        t += duration
    return TrackSamples.concatenate(pieces)


def _item(
    seq: int, frame: int, command: int, params: tuple[float, float, float, float], x: int, y: int,
    z: float,
) -> MissionItem:  # fmt: skip
    return MissionItem(seq, frame, command, 0, 1, *params, x, y, z)


def plan_loiter(waypoints: list[Waypoint], scenario: Scenario) -> Loiter:
    """Return the final loiter: the plan's last point at the scenario's loiter radius.

    :func:`planner.ends.flown_route` put that point clear of the zones.
    """
    return Loiter(waypoints[-1].north_km, waypoints[-1].east_km, scenario.loiter_radius_km)


def _speed_threshold_m_s(waypoints: list[Waypoint], options: ConversionOptions) -> float:
    if options.speed_change_threshold_m_s is not None:
        return options.speed_change_threshold_m_s
    fastest = max((w.speed_m_s or 0.0) for w in waypoints)
    return max(SPEED_CHANGE_FLOOR_M_S, SPEED_CHANGE_FRACTION * fastest)


def mission_items(
    waypoints: list[Waypoint], scenario: Scenario, options: ConversionOptions, loiter: Loiter
) -> tuple[list[MissionItem], list[SpeedCommand]]:
    """Return a waypoint route as items, and the speed commands among them.

    Home slot (ArduPilot), NAV_TAKEOFF (if the scenario takes off), then per waypoint its
    NAV_WAYPOINT and, where the commanded airspeed changes, a DO_CHANGE_SPEED (airspeed) for the
    segment that starts there, and last NAV_LOITER_UNLIM at ``loiter``.
    """
    origin = scenario.origin
    geo = local_to_geodetic(
        origin, [w.north_km for w in waypoints], [w.east_km for w in waypoints], 0.0
    )
    lat_e7 = np.rint(geo.lat_deg * 1e7).astype(np.int64)
    lon_e7 = np.rint(geo.lon_deg * 1e7).astype(np.int64)
    altitude_m = scenario.vehicle.altitude_km * 1000.0  # above home (the paper's flat model)
    home = local_to_geodetic(origin, 0.0, 0.0, 0.0)
    home_e7 = round(float(home.lat_deg) * 1e7), round(float(home.lon_deg) * 1e7)
    items: list[MissionItem] = []
    nav = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    if options.profile == "ardupilot":
        # Seq 0 is home on ArduPilot; the vehicle overwrites it, but the slot must be filled.
        items.append(_item(0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0),
                           *home_e7, origin.alt_m))  # fmt: skip
    if scenario.ends.takeoff:
        # ArduPlane climbs along its heading and ignores the position; PX4 climbs toward it.
        at = home_e7 if options.profile == "ardupilot" else (int(lat_e7[0]), int(lon_e7[0]))
        items.append(_item(len(items), nav, MAV_CMD_NAV_TAKEOFF,
                           (TAKEOFF_PITCH_DEG, 0.0, 0.0, 0.0), *at, altitude_m))  # fmt: skip
    threshold = _speed_threshold_m_s(waypoints, options)
    commands: list[SpeedCommand] = []
    for i, w in enumerate(waypoints):
        items.append(_item(len(items), nav, MAV_CMD_NAV_WAYPOINT,
                           (0.0, round(w.acceptance_m, 1), 0.0, 0.0), int(lat_e7[i]),
                           int(lon_e7[i]), altitude_m))  # fmt: skip
        # The segment from here: both autopilots run the DO items after a NAV item once it is
        # reached (ArduPlane SITL: "Reached waypoint #20", then "Mission: 21 ChangeSpeed"), so a
        # segment's speed follows the waypoint it starts from.
        ground = waypoints[i + 1].speed_m_s if i + 1 < len(waypoints) else None
        if ground is not None:
            after = waypoints[i + 1]
            track = math.atan2(after.east_km - w.east_km, after.north_km - w.north_km)
            airspeed = round(airspeed_for(ground, track, options.wind), 2)
            if not commands or abs(airspeed - commands[-1].airspeed_m_s) > threshold:
                commands.append(
                    SpeedCommand(len(items), airspeed, ground, math.degrees(track) % 360.0)
                )
                change = (SPEED_TYPE_AIRSPEED, airspeed, -1.0, 0.0)
                items.append(_item(len(items), MAV_FRAME_MISSION, MAV_CMD_DO_CHANGE_SPEED,
                                   change, 0, 0, 0.0))  # fmt: skip
    centre = local_to_geodetic(origin, loiter.north_km, loiter.east_km, 0.0)
    # param3 > 0: clockwise. The last waypoint is the loiter's centre (planned to be clear).
    items.append(_item(len(items), nav, MAV_CMD_NAV_LOITER_UNLIM,
                       (0.0, 0.0, round(1000.0 * loiter.radius_km, 1), 0.0),
                       round(float(centre.lat_deg) * 1e7), round(float(centre.lon_deg) * 1e7),
                       altitude_m))  # fmt: skip
    items[0] = replace(items[0], current=1)
    return items, commands


def require_flyable(plan: PlanDocument) -> None:
    """Raise :class:`ConversionError` for a plan with a failed leg (its samples must not fly)."""
    failed = [i for i, s in enumerate(plan.statuses) if s == "failed"]
    if failed:
        raise ConversionError(
            f"legs{failed}.status: got 'failed', expected converged legs (a failed leg's samples "
            "must not be flown; re-plan first)"
        )


def convert_plan(
    plan: PlanDocument | MissionPlan, options: ConversionOptions | None = None
) -> MissionConversion:
    """Turn a planned mission into MISSION_ITEM_INT items for ``options.profile``.

    Parameters
    ----------
    plan
        A plan from :func:`planner.plan` or its document read back from JSON. A plan with
        a failed leg is refused (:class:`ConversionError`): its samples must not be flown.
    options
        Profile, decimation tolerance and speed-change threshold.

    Returns
    -------
    MissionConversion
        Items (seq from 0, the first marked current), waypoints, and the reference-evaluated
        metrics of the waypoint polyline beside the optimised track's (worked out when read).
    """
    options = options or ConversionOptions()
    if not isinstance(plan, PlanDocument):
        plan = plan.to_document()
    require_flyable(plan)
    scenario: Scenario = plan.scenario
    waypoints = plan_waypoints(plan, options)
    origin = scenario.origin
    loiter = plan_loiter(waypoints, scenario)
    items, speed_commands = mission_items(waypoints, scenario, options, loiter)
    return MissionConversion(
        items=items,
        speed_commands=speed_commands,
        loiter=loiter,
        geofence=geofence(plan, loiter),
        waypoints=waypoints,
        options=options,
        plan=plan,
        home=(origin.lat_deg, origin.lon_deg, origin.alt_m),
    )
