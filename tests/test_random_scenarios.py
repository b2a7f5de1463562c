"""Robustness on scenarios nobody chose: 30 seeded random missions, judged by the tables.

Each scenario: a 2-leg route over about 100-200 km, 1-3 radars (40 km zones) scattered near it,
the paper's vehicle. Every plan is scored by the reference evaluator, and must
- keep its limits on the 1 s samples (speed within 1 %, turns within 2 % of the minimum radius),
- score no worse than flying each leg straight from its heading (by the leg's reference cost),
- stay unseen (under 0.05 expected detecting scans) where a zone-free path exists between
  every leg's ends and no route point is inside a zone,
- and waste little outside the zones (pieces with ends 20 km or more apart).
"""

from __future__ import annotations

import itertools
import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from planner.mission import MissionPlan, plan_mission
from planner.scenario import Radar, RoutePoint, Scenario, Vehicle
from planner.zone_free import Disk, shortest_zone_free_path

SCENARIOS = 30
VEHICLE = Vehicle(
    altitude_km=12.0, speed_min_km_s=0.12, speed_max_km_s=0.25, min_turn_radius_km=5.0
)


def random_scenario(seed: int) -> Scenario:
    """A seeded mission: 3 route points, 1-3 radars near the route."""
    rng = np.random.default_rng(seed)
    points = [np.zeros(2)]
    heading = rng.uniform(0, 2 * math.pi)
    for _ in range(2):
        heading += rng.uniform(-2.0, 2.0)
        length = rng.uniform(60.0, 110.0)
        points.append(points[-1] + length * np.array([math.cos(heading), math.sin(heading)]))
    radars = []
    for k in range(int(rng.integers(1, 4))):
        along = points[int(rng.integers(0, 2))] + rng.uniform(0.2, 0.8) * (
            points[int(rng.integers(1, 3))] - points[0]
        )
        offset = rng.uniform(-60.0, 60.0, 2)
        n, e = along + offset
        radars.append(Radar(name=f"R{k + 1}", north_km=float(n), east_km=float(e)))
    return Scenario(
        name=f"random-{seed}",
        origin={"lat_deg": 35.0, "lon_deg": -117.0},  # type: ignore[arg-type]
        vehicle=VEHICLE,
        radars=radars,
        route=[
            RoutePoint(name=f"P{i}", north_km=float(p[0]), east_km=float(p[1]))
            for i, p in enumerate(points)
        ],
    )


@pytest.fixture(scope="module")
def plans() -> list[MissionPlan]:
    # Two processes, one per core: the planner is single-threaded and the suite waits on it.
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(_plan_seeded, range(SCENARIOS)))


def _plan_seeded(seed: int) -> MissionPlan:
    return plan_mission(random_scenario(seed))


def _zone_free_route_exists(scenario: Scenario) -> bool:
    disks = [Disk(r.north_km, r.east_km, r.engagement_radius_km) for r in scenario.radars]
    route = [(p.north_km, p.east_km) for p in scenario.route]
    return all(
        shortest_zone_free_path(a, b, disks) is not None for a, b in itertools.pairwise(route)
    )


def test_random_missions_plan_and_keep_their_limits(plans: list[MissionPlan]) -> None:
    for plan in plans:
        assert plan.succeeded, plan.scenario.name
        for leg in plan.legs:
            limits = leg.metrics.limits
            assert limits is not None and limits.holds(), (plan.scenario.name, leg.index, limits)


def test_random_missions_never_score_worse_than_flying_them_straight(
    plans: list[MissionPlan],
) -> None:
    """Per leg, against the straight flight the aircraft can fly from its heading (the polyline
    through the route points is no reference: its corners are unflyable, up to 24x too tight)."""
    for plan in plans:
        for leg in plan.legs:
            assert leg.reference_cost <= leg.turn_then_straight_reference_cost * (1 + 1e-9), (
                plan.scenario.name, leg.index,
            )  # fmt: skip


def test_random_missions_stay_unseen_where_a_zone_free_path_exists(
    plans: list[MissionPlan],
) -> None:
    judged = 0
    for plan in plans:
        if _zone_free_route_exists(plan.scenario):
            judged += 1
            assert plan.metrics.expected_detections < 0.05, (
                plan.scenario.name, plan.metrics.expected_detections,
            )  # fmt: skip
    assert judged >= SCENARIOS // 3  # the set is not all walled-in routes


def test_random_missions_waste_little_flight_outside_the_zones(plans: list[MissionPlan]) -> None:
    """Measured: 3 of the 71 legs are still over 1.25x (1.36 and 1.98: S-bends before a target
    inside a zone, whose straightened start scored worse on the tables, and a detour round the
    far side of a zone after the near side's start ended infeasible; 1.28, seed 26, since the
    straightened start's finer limit points of 2026-12-24, 2 before). On seeds 30-89 it is 5 of
    their 139 legs, against 6 before that change: the same 8 of 210 in all. That is the state
    this guards, not the goal (issue 13's note)."""
    ratios = [leg.detour.worst_ratio for plan in plans for leg in plan.legs if leg.detour]
    assert len(ratios) >= 2 * SCENARIOS
    over = [r for r in ratios if r > 1.25]
    assert len(over) <= 3 and max(ratios) <= 2.0, sorted(ratios)[-5:]


def test_a_straightened_start_that_loses_on_fine_limit_points_is_tried_on_the_scenarios(
    plans: list[MissionPlan],
) -> None:
    """Seed 3's first leg: its best bow flies 1.46x the shortest zone-free path outside the
    zones. The straightened start on twice the limit points lost to it (measured 73.6k against
    72.9k on the tables); on the scenario's points it won (71.6k, 1.03x)."""
    leg = plans[3].legs[0]
    lines = [a.line() for a in leg.attempts]
    retries = [a for a in leg.attempts if a.start == "straightened"]
    assert len(retries) == 2, lines
    fine, usual = retries
    bowed = min(a.reference_cost or math.inf for a in leg.attempts if a.start == "bowed")
    assert fine.reference_cost is not None and fine.reference_cost > bowed, lines
    assert usual.reference_cost == pytest.approx(leg.reference_cost) and leg.reference_cost < bowed
    assert leg.detour is not None and leg.detour.worst_ratio <= 1.25, leg.detour
