"""Wasted flight outside the zones: the zone-free shortest path and the per-leg detour report.

The tangent-graph path is checked against closed forms and against an independent reference:
the visibility graph of regular polygons inscribed in and circumscribed about the circles
(shapely for the visibility tests, scipy's Dijkstra), whose shortest paths bracket the circles'.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import shapely
from scipy.sparse import coo_array
from scipy.sparse.csgraph import dijkstra

from planner import zone_free
from planner.detour import detour_report, straightened_samples, zone_free_flight
from planner.mission import MissionPlan
from planner.scenario import Radar
from planner.track import TrackSamples, resample_polyline
from planner.zone_free import ZONE_SEARCH_FIRST_BOUND, Disk, shortest_zone_free_path


def _polygon_path_km(
    start: tuple[float, float],
    end: tuple[float, float],
    disks: list[Disk],
    sides: int,
    scale: float,
) -> float:
    """Shortest path around regular ``sides``-gons of radius ``scale`` x r (visibility graph)."""
    polygons = [
        shapely.Polygon(
            [
                (d.north_km + scale * d.radius_km * math.cos(a),
                 d.east_km + scale * d.radius_km * math.sin(a))
                for a in np.linspace(0, 2 * math.pi, sides, endpoint=False)
            ]
        )
        for d in disks
    ]  # fmt: skip
    # The obstacles a hair smaller: a segment along an edge or through a corner is allowed.
    blocked = shapely.union_all([p.buffer(-1e-7) for p in polygons])
    shapely.prepare(blocked)
    union = shapely.union_all(polygons)
    nodes = [start, end] + [
        c for p in polygons for c in p.exterior.coords[:-1] if not union.contains(shapely.Point(c))
    ]
    pairs = list(itertools.combinations(range(len(nodes)), 2))
    lines = shapely.linestrings([[nodes[i], nodes[j]] for i, j in pairs])
    free = ~shapely.intersects(lines, blocked)
    rows = [i for (i, _), ok in zip(pairs, free, strict=True) if ok]
    cols = [j for (_, j), ok in zip(pairs, free, strict=True) if ok]
    weights = [math.dist(nodes[i], nodes[j]) for i, j in zip(rows, cols, strict=True)]
    graph = coo_array((weights, (rows, cols)), shape=(len(nodes),) * 2).tocsr()
    return float(dijkstra(graph, directed=False, indices=0)[1])


def test_around_one_disk_matches_the_closed_form() -> None:
    """From 2r before the centre to 2r after it: 2 r sqrt(3) of tangents and an arc of pi/3."""
    r = 40.0
    path = shortest_zone_free_path((-80.0, 0.0), (80.0, 0.0), [Disk(0.0, 0.0, r)])
    assert path is not None
    assert path.length_km == pytest.approx(r * (2 * math.sqrt(3) + math.pi / 3), rel=1e-12)
    # The sampled path stays outside the disk (its arc is drawn circumscribed).
    drawn = shapely.LineString(path.points_km)
    assert drawn.distance(shapely.Point(0.0, 0.0)) >= r - 1e-9
    assert drawn.length == pytest.approx(path.length_km, rel=1e-3)


def test_clear_line_ends_inside_and_walled_off() -> None:
    disks = [Disk(0.0, 0.0, 10.0)]
    clear = shortest_zone_free_path((20.0, -50.0), (20.0, 50.0), disks)
    assert clear is not None and clear.length_km == pytest.approx(100.0)
    assert shortest_zone_free_path((5.0, 0.0), (50.0, 0.0), disks) is None  # start inside
    ring = [Disk(30 * math.cos(a), 30 * math.sin(a), 9.0) for a in np.linspace(0, 6.2, 12)]
    assert shortest_zone_free_path((0.0, 0.0), (100.0, 0.0), ring) is None  # walled in


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_fields_bracketed_by_polygon_paths(seed: int) -> None:
    """Random zones (some overlapping) between two points: inscribed <= ours <= circumscribed."""
    rng = np.random.default_rng(seed)
    disks = [
        Disk(float(n), float(e), float(r))
        for n, e, r in zip(
            rng.uniform(-60, 60, 4), rng.uniform(-30, 30, 4), rng.uniform(10, 30, 4), strict=True
        )
    ]
    start, end = (-120.0, float(rng.uniform(-20, 20))), (120.0, float(rng.uniform(-20, 20)))
    ours = shortest_zone_free_path(start, end, disks)
    assert ours is not None
    sides = 128
    inner = _polygon_path_km(start, end, disks, sides, 1.0)
    outer = _polygon_path_km(start, end, disks, sides, 1.0 / math.cos(math.pi / sides))
    assert inner - 1e-6 <= ours.length_km <= outer + 1e-6, (inner, ours.length_km, outer)
    assert outer / inner < 1 + 5e-4  # the bracket is tight enough to mean something
    drawn = shapely.LineString(ours.points_km)
    for d in disks:
        assert drawn.distance(shapely.Point(d.north_km, d.east_km)) >= d.radius_km - 1e-6


@pytest.mark.parametrize("seed", [4, 5, 6])
def test_search_among_near_zones_finds_the_path_of_all_of_them(seed: int) -> None:
    """Dense fields: the search among the zones a path can reach equals the one among all."""
    rng = np.random.default_rng(seed)
    disks = [
        Disk(float(n), float(e), float(r))
        for n, e, r in zip(
            rng.uniform(-250, 250, 60), rng.uniform(-250, 250, 60), rng.uniform(8, 25, 60),
            strict=True,
        )
    ]  # fmt: skip
    disks = [d for d in disks if math.hypot(d.north_km + 90, d.east_km) > d.radius_km]
    disks = [d for d in disks if math.hypot(d.north_km - 90, d.east_km) > d.radius_km]
    start, end = (-90.0, 0.0), (90.0, 0.0)
    every = zone_free._search(np.array(start), np.array(end), disks)
    near = shortest_zone_free_path(start, end, disks)
    assert every is not None and near is not None
    assert near.length_km == pytest.approx(every.length_km, rel=1e-12)
    # The same track: its arcs may be drawn in other steps (more tangent points on a circle
    # among all zones), each circumscribed, so within r (1 / cos(1 / 32) - 1) < 0.02 km.
    drawn = shapely.LineString(near.points_km)
    assert drawn.hausdorff_distance(shapely.LineString(every.points_km)) < 0.02


def test_a_detour_longer_than_the_first_bound_is_still_the_shortest() -> None:
    """A wall across the line forces a path far over 4/3 of it.

    The first search sees only the wall's middle five zones and goes round them through the
    sixth; the path that counts goes round the whole wall, and the zones far off stay out.
    """
    wall = [Disk(0.0, e, 10.0) for e in np.arange(-60.0, 61.0, 15.0)]
    far = [Disk(n, e, 10.0) for n in (-150.0, 150.0) for e in (-150.0, 150.0)]
    start, end = (-20.0, 0.0), (20.0, 0.0)
    path = shortest_zone_free_path(start, end, wall + far)
    assert path is not None and path.length_km > ZONE_SEARCH_FIRST_BOUND * 40.0
    sides = 48
    inner = _polygon_path_km(start, end, wall, sides, 1.0)
    outer = _polygon_path_km(start, end, wall, sides, 1.0 / math.cos(math.pi / sides))
    assert inner - 1e-6 <= path.length_km <= outer + 1e-6, (inner, path.length_km, outer)


def _flown(points: list[tuple[float, float]]) -> TrackSamples:
    return resample_polyline(points, 0.25)


def test_detour_report_of_tracks_worked_out_by_hand() -> None:
    radars = [Radar(north_km=0.0, east_km=0.0, engagement_radius_km=40.0)]
    # Straight past the zone: one piece, flown as short as it can be.
    straight = detour_report(_flown([(-100.0, 50.0), (100.0, 50.0)]), radars)
    assert [round(p.ratio, 6) for p in straight.pieces] == [1.0]
    # A 30 km dog-leg out and back on a 200 km line: flown 2 sqrt(100^2 + 30^2) = 208.81 km.
    bent = detour_report(_flown([(-100.0, 60.0), (0.0, 90.0), (100.0, 60.0)]), radars)
    assert bent.pieces[0].flown_km == pytest.approx(2 * math.hypot(100, 30), rel=1e-6)
    assert bent.worst_ratio == pytest.approx(2 * math.hypot(100, 30) / 200.0, rel=1e-6)
    # Through the zone: two pieces outside it, each straight (60 km before, 60 km after).
    through = detour_report(_flown([(-100.0, 0.0), (100.0, 0.0)]), radars)
    assert [round(p.flown_km) for p in through.pieces] == [60, 60]
    assert through.worst_ratio == pytest.approx(1.0, abs=1e-3)
    # Pieces shorter than 20 km end to end are not judged.
    assert detour_report(_flown([(-50.0, 0.0), (50.0, 0.0)]), radars).pieces == []


def test_straightened_samples_cut_the_dog_leg_and_keep_the_rest() -> None:
    radars = [Radar(north_km=0.0, east_km=0.0, engagement_radius_km=40.0)]
    track = _flown([(-100.0, 60.0), (0.0, 90.0), (100.0, 60.0)])
    report = detour_report(track, radars)
    new = straightened_samples(track, report, radars, 1.02, 0.25, 0.0)
    assert new is not None
    assert new.t_s[-1] - new.t_s[0] == pytest.approx(200.0 / 0.25, abs=1.0)
    assert np.max(np.abs(new.north_km - np.clip(new.north_km, -100, 100))) == 0.0
    assert np.allclose(new.east_km, 60.0, atol=1e-9)
    assert straightened_samples(track, report, radars, 1.5, 0.25, 0.0) is None  # under limit


def test_fig9_wastes_no_flight_outside_the_zones(fig9_plan: MissionPlan) -> None:
    """Before: T1 -> W2 flew 1.47x and W1 -> T1 1.59x the shortest zone-free path."""
    for leg in fig9_plan.legs:
        report = detour_report(leg.samples, fig9_plan.scenario.radars)
        assert report.worst_ratio <= 1.25, (leg.index, report)
        assert leg.detour is not None and leg.detour.worst_ratio == pytest.approx(
            report.worst_ratio
        )
    # The paper's six legs (the seventh flies out of R3 tail-out): 126.8 expected detecting
    # scans before these changes, 126.6 with them; the issue asks for no worse than 127.
    six = sum(leg.metrics.expected_detections for leg in fig9_plan.legs[:6])
    assert six <= 127.0


def test_fig9s_straightened_start_keeps_its_limits_without_repairs(fig9_plan: MissionPlan) -> None:
    """T1 -> W2's straightened start, on twice the spline pieces, has twice the limit points.

    Measured: 52 iterations, no repair round, and it is the leg's choice (101.7k on the tables
    against the best bow's 109.8k). With the scenario's 100 points on 20 pieces (before
    2026-12-24) its turn out of T1 broke the limit by 6 % between points 4.7 s apart, and the
    repair took three rounds (131 of the retry's 190 iterations) as the excess slid from point
    to point.
    """
    leg = fig9_plan.legs[2]
    retries = [a for a in leg.attempts if a.start == "straightened"]
    assert len(retries) == 1, [a.line() for a in leg.attempts]
    retry = retries[0]
    assert retry.ipopt_status == "Solve_Succeeded" and retry.limit_rounds == 0, retry.line()
    assert retry.reference_cost == pytest.approx(leg.reference_cost)
    bows = [a.reference_cost for a in leg.attempts if a.start == "bowed" and a.reference_cost]
    assert leg.reference_cost < 0.95 * min(bows)
    assert leg.metrics.limits is not None and leg.metrics.limits.holds()


def test_zone_free_flight_leads_out_then_goes_round_the_widened_zones() -> None:
    """From 2r before a zone to 2r after it, led 10 km out due east first, 2 km clear."""
    radar = Radar(name="R", north_km=0.0, east_km=0.0, engagement_radius_km=40.0)
    flight = zone_free_flight((-80.0, 0.0), (0.0, 1.0), (80.0, 0.0), [radar], 0.25, 10.0, 5.0, 2.0)
    assert flight is not None
    assert flight.t_s[0] == 5.0
    # It leaves along the heading: 10 km east of the start, at the top speed throughout.
    at_40_s = int(np.searchsorted(flight.t_s, 45.0))
    assert (flight.north_km[at_40_s], flight.east_km[at_40_s]) == pytest.approx((-80.0, 10.0))
    speed = np.hypot(flight.velocity_north_km_s, flight.velocity_east_km_s)
    assert speed == pytest.approx(0.25)
    # It keeps the 2 km clearance (corners of the sampled arc are circumscribed), and is the
    # shortest such path from the lead point: 10 km plus the widened circle's closed form.
    track = shapely.LineString(np.column_stack([flight.north_km, flight.east_km]))
    assert track.distance(shapely.Point(0.0, 0.0)) >= 42.0 - 1e-6
    around = shortest_zone_free_path((-80.0, 10.0), (80.0, 0.0), [Disk(0.0, 0.0, 42.0)])
    assert around is not None
    assert track.length == pytest.approx(10.0 + around.length_km, rel=1e-3)
    # No zone on the line: the straight start is that flight already. An end in a zone: none.
    assert zone_free_flight((-80.0, 50.0), None, (80.0, 50.0), [radar], 0.25, 10.0) is None
    assert zone_free_flight((-80.0, 0.0), None, (0.0, 10.0), [radar], 0.25, 10.0) is None


def test_fig7_starts_from_the_zone_free_flight_and_needs_no_other(fig7_plan: MissionPlan) -> None:
    """Its straight start ran 71 iterations into a poor optimum (848,640); this one 25."""
    (leg,) = fig7_plan.legs
    assert [a.start for a in leg.attempts] == ["zone_free"]
    assert leg.metrics.time_in_zones_s == 0.0
    assert leg.detour is not None and leg.detour.worst_ratio <= 1.02
