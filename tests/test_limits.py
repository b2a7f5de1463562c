"""Limits on the flown samples: the check against flights worked out by hand, and every plan.

The plans are checked with an independent reference: speed from the sampled velocities, and the
turn radius as the circumradius of three consecutive sampled positions (not the heading
gradient :func:`planner.track.curvature_per_km` that the planner's own check uses).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.arrays import FloatArray
from planner.leg.candidates import Candidate, choose_within_limits, same_solve
from planner.leg.judging import LegReferences
from planner.leg.multistart import LegStarts
from planner.leg.nlp import Row
from planner.leg.refinement import BREACH_SPREAD_S, CHECK_SPACING_S, breach_tau, repair_limits
from planner.leg.solver import LegSolution
from planner.leg.starts import relevant_radars
from planner.leg.transcription import transcription_for
from planner.limits import limit_breaches, limit_margins, stretch_margins
from planner.mission import MissionPlan, leg_boundary, plan_mission
from planner.scenario import Radar, RoutePoint, Scenario, SolverOptions, Vehicle
from planner.track import TrackSamples

REVERSAL_VEHICLE = Vehicle(
    altitude_km=3.0, speed_min_km_s=0.09, speed_max_km_s=0.21, min_turn_radius_km=2.0
)


def _circle(
    radius_km: float, speed_km_s: float, seconds: float, spacing_s: float = 1.0
) -> TrackSamples:
    t = np.arange(0.0, seconds + 1e-9, spacing_s)
    angle = speed_km_s * t / radius_km
    return TrackSamples(
        t,
        radius_km * np.sin(angle),
        radius_km * (1 - np.cos(angle)),
        speed_km_s * np.cos(angle),
        speed_km_s * np.sin(angle),
    )


def test_margins_of_circles_flown_by_hand() -> None:
    """A 1.65 km circle at 0.2 km/s against a 2 km radius and 0.09-0.21 km/s (worked out)."""
    tight = limit_margins(_circle(1.65, 0.2, 120.0), REVERSAL_VEHICLE)
    assert tight.curvature_ratio == pytest.approx(2.0 / 1.65, rel=1e-3)
    assert tight.turn_radius_ratio == pytest.approx(1.65 / 2.0, rel=1e-3)
    assert tight.speed_max_ratio == pytest.approx(0.2 / 0.21, rel=1e-9)
    assert tight.speed_min_ratio == pytest.approx(0.2 / 0.09, rel=1e-9)
    assert not tight.holds()
    # 1.97 km is 98.5 % of the minimum radius, 0.2115 km/s 0.7 % over the top speed: within the
    # reported tolerances (2 %, 1 %); 0.2142 km/s (2 % over) is not.
    assert limit_margins(_circle(1.97, 0.2115, 120.0), REVERSAL_VEHICLE).holds()
    assert not limit_margins(_circle(3.0, 0.2142, 120.0), REVERSAL_VEHICLE).holds()
    assert not limit_margins(_circle(3.0, 0.088, 120.0), REVERSAL_VEHICLE).holds()  # 2 % slow
    with pytest.raises(ValueError, match=r"samples: got spacing up to 2 s, expected <= 1"):
        limit_margins(_circle(3.0, 0.2, 120.0, spacing_s=2.0), REVERSAL_VEHICLE)


def test_a_track_resampled_at_1_s_is_the_circle_at_those_times() -> None:
    """A 0.5 s circle put on the 1 s grid: every other sample, to interpolation's error."""
    fine = _circle(1.65, 0.2, 60.0, spacing_s=0.5)
    coarse = fine.resampled(1.0)
    np.testing.assert_allclose(coarse.t_s, np.arange(0.0, 60.0 + 1e-9, 1.0), atol=1e-12)
    exact = _circle(1.65, 0.2, 60.0)
    np.testing.assert_allclose(coarse.north_km, exact.north_km, atol=1e-12)
    np.testing.assert_allclose(coarse.velocity_east_km_s, exact.velocity_east_km_s, atol=1e-12)
    # Between samples, interpolation is on the chord: at 0.75 s (the midpoint of 0.5 and 1.0 s)
    # inside the circle by the sagitta (0.5 s x 0.2 km/s)^2 / (8 x 1.65 km) = 0.758 m.
    between = fine.resampled(0.75)
    inside_km = 1.65 - np.hypot(between.north_km, between.east_km - 1.65)
    assert float(np.max(inside_km)) == pytest.approx(0.1**2 / (8 * 1.65), rel=2e-3)


def _unwinding_turn(
    curvature0_per_km: float, rate_per_km2: float, speed_km_s: float, seconds: float
) -> TrackSamples:
    """A turn loosening linearly along the arc: curvature ``k0 - a s`` (a clothoid), at 1 s.

    Its heading, ``k0 s - a s^2 / 2``, is quadratic in the arc, so a central difference reads
    the curvature at a sample exactly and a one-sided one reads it half a sample later.
    """
    fine_t = np.linspace(0.0, seconds, int(seconds) * 1000 + 1)
    arc = speed_km_s * fine_t
    heading = curvature0_per_km * arc - rate_per_km2 * arc**2 / 2
    from scipy.integrate import cumulative_trapezoid

    north = cumulative_trapezoid(speed_km_s * np.cos(heading), fine_t, initial=0.0)
    east = cumulative_trapezoid(speed_km_s * np.sin(heading), fine_t, initial=0.0)
    every = slice(None, None, 1000)
    return TrackSamples(
        fine_t[every], north[every], east[every],
        speed_km_s * np.cos(heading[every]), speed_km_s * np.sin(heading[every]),
    )  # fmt: skip


def test_a_stretch_of_a_flight_reads_its_turns_as_the_whole_flight_does() -> None:
    """A window beginning in a loosening turn: its tightest turn is at its first sample.

    Worked out: curvature 0.25 - 0.01 s /km at 0.25 km/s, so 40 s (10 km) in it is 0.15 /km,
    0.75 of a 5 km minimum radius. Cut out first, the window reads its first sample one-sided,
    as 0.15 - 0.01 x 0.125 /km (0.8 % looser): a turn's figure then depends on where a window
    begins.
    """
    vehicle = Vehicle(
        altitude_km=3.0, speed_min_km_s=0.1, speed_max_km_s=0.3, min_turn_radius_km=5.0
    )
    flight = _unwinding_turn(0.25, 0.01, 0.25, 80.0)
    stretch = stretch_margins(flight, vehicle, 40.0, 80.0)
    assert stretch.curvature_ratio == pytest.approx(0.15 * 5.0, rel=2e-4)
    assert stretch.sample_spacing_s == pytest.approx(1.0)
    cut_first = limit_margins(flight.between(40.0, 80.0), vehicle)
    assert cut_first.curvature_ratio == pytest.approx((0.15 - 0.00125) * 5.0, rel=2e-4)
    # The flight's own ends are read one-sided as they must be: its first sample as 0.25 - 0.00125.
    assert stretch_margins(flight, vehicle, 0.0, 80.0).curvature_ratio == pytest.approx(
        (0.25 - 0.00125) * 5.0, rel=2e-4
    )


def test_breaches_are_separate_peaks_worst_first() -> None:
    """Two speed bumps (1 % and 3 % over), a 5 % tight turn, a 0.1 % bump (below tolerance)."""
    n = 200
    speed = np.full(n, 0.2)
    curvature = np.full(n, 0.1)  # radius 10 km: no breach
    speed[20], speed[100], speed[150] = 0.21 * 1.01, 0.21 * 1.03, 0.21 * 1.001
    curvature[60] = 1.05 / 2.0
    assert limit_breaches(speed, curvature, REVERSAL_VEHICLE, most=5).tolist() == [20, 60, 100]
    assert limit_breaches(speed, curvature, REVERSAL_VEHICLE, most=2).tolist() == [60, 100]
    assert limit_breaches(speed, curvature, REVERSAL_VEHICLE, most=0).tolist() == []
    speed[0] = 0.05  # under the minimum at the very first sample: a peak at the end counts
    assert 0 in limit_breaches(speed, curvature, REVERSAL_VEHICLE, most=5).tolist()


def _circumradius_km(samples: TrackSamples) -> FloatArray:
    """Radius of the circle through each three consecutive positions (inf where collinear)."""
    p = np.column_stack([samples.north_km, samples.east_km])
    a, b, c = p[:-2], p[1:-1], p[2:]
    ab, bc, ca = (np.linalg.norm(u - v, axis=1) for u, v in ((a, b), (b, c), (c, a)))
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        radius: FloatArray = np.where(cross > 1e-12, ab * bc * ca / (2 * cross), np.inf)
    return radius


def reversal_scenario(radars: list[Radar], limit_rounds: int = 3) -> Scenario:
    """A route that turns back by 150 degrees at W (2 km turn radius, 0.09-0.21 km/s)."""
    back = math.radians(150.0)
    w = (60.0, 0.0)
    c = (w[0] + 60.0 * math.cos(back), w[1] + 60.0 * math.sin(back))
    return Scenario(
        name="reversal",
        origin={"lat_deg": 35.0, "lon_deg": -117.0},  # type: ignore[arg-type]
        vehicle=REVERSAL_VEHICLE,
        radars=radars,
        route=[
            RoutePoint(name="A", north_km=0.0, east_km=0.0),
            RoutePoint(name="W", north_km=w[0], east_km=w[1]),
            RoutePoint(name="C", north_km=c[0], east_km=c[1]),
        ],
        solver=SolverOptions(limit_rounds=limit_rounds),
    )


REVERSAL_RADARS = {
    "one radar": [Radar(name="R", north_km=70.0, east_km=30.0)],
    "two radars": [
        Radar(name="R1", north_km=20.0, east_km=-30.0),
        Radar(name="R2", north_km=40.0, east_km=50.0),
    ],
}


@pytest.fixture(scope="module", params=sorted(REVERSAL_RADARS))
def reversal_plan(request: pytest.FixtureRequest) -> MissionPlan:
    return plan_mission(reversal_scenario(REVERSAL_RADARS[request.param]))


def _assert_within_limits(plan: MissionPlan) -> None:
    vehicle = plan.scenario.vehicle
    radius_km = vehicle.min_turn_radius_km
    for leg in plan.legs:
        samples = leg.samples
        assert float(np.max(np.diff(samples.t_s))) <= 1.0 + 1e-9
        speed = np.hypot(samples.velocity_north_km_s, samples.velocity_east_km_s)
        assert speed.max() <= vehicle.speed_max_km_s * 1.01, (leg.index, speed.max())
        assert speed.min() >= vehicle.speed_min_km_s * 0.99, (leg.index, speed.min())
        radius = _circumradius_km(samples)
        assert radius.min() >= 0.98 * radius_km, (leg.index, radius.min())
        assert leg.metrics.limits is not None and leg.metrics.limits.holds()
        assert leg.metrics.limits.speed_max_ratio == pytest.approx(
            speed.max() / vehicle.speed_max_km_s, rel=1e-9
        )
        if leg.status != "succeeded" or radius.min() >= 2 * radius_km:
            continue  # a straight_line leg's trajectory is only an interpolant of its samples
        # The tightest turn of the solved spline itself, through 0.05 s samples (converged: a
        # peak a few seconds long is 5 % wider through 1 s samples, seen on the reversal's second
        # leg): it keeps 98 % of the minimum radius too, and the leg's recorded margin (heading
        # differences on the 1 s samples) agrees with it within 2 % (1.5 % apart there).
        fine = _circumradius_km(leg.trajectory.sample(0.05)).min()
        assert fine >= 0.98 * radius_km, (leg.index, fine)
        assert radius_km / leg.metrics.limits.curvature_ratio == pytest.approx(fine, rel=0.02)
    assert plan.metrics.limits is not None and plan.metrics.limits.holds()


def test_paper_figures_keep_their_limits_between_limit_points(
    fig7_plan: MissionPlan, fig8_plan: MissionPlan, fig9_plan: MissionPlan
) -> None:
    """fig9 broke them before: 0.2511 km/s of 0.25, curvature 0.2036 /km of 0.2 (and 2 % tight)."""
    for plan in (fig7_plan, fig8_plan, fig9_plan):
        _assert_within_limits(plan)


def test_a_reversal_keeps_its_limits_on_the_flown_samples(reversal_plan: MissionPlan) -> None:
    """The 150-degree reversal: the turn lasts less than the 15 s between fixed limit points."""
    _assert_within_limits(reversal_plan)


def _reversal_leg(radars: str, index: int) -> LegStarts:
    """The starts of one leg of the reversal (the second from the first's planned end)."""
    scenario = reversal_scenario(REVERSAL_RADARS[radars])
    previous = plan_mission(scenario).legs[0] if index else None
    boundary = leg_boundary(scenario, index, previous)
    return LegStarts(
        scenario, boundary, 0.0, relevant_radars(scenario, boundary),
        LegReferences.of(scenario, boundary, 0.0),
    )  # fmt: skip


#: Starts of the one-radar reversal's second leg whose solves turned too tight between limit
#: points when measured: the bow at -76 km 3 % too tight where CI ran, 0.7 % on another machine
#: (another compiler's library: the same NLP, other rounding), where -70 km and the straight
#: start were 2.9 % too tight. The repair tests take the first that breaks the 2 % tolerance.
BREAKING_OFFSETS_KM = (-76.0, -70.0, -80.0, 0.0)


def _breaking_solve(starts: LegStarts) -> LegSolution:
    """The first solve of :data:`BREAKING_OFFSETS_KM` turning under 98 % of the minimum radius."""
    radius_km = starts.scenario.vehicle.min_turn_radius_km
    seen = []
    for offset in BREAKING_OFFSETS_KM:
        solution = starts.strategy.solve(offset)
        tightest = _circumradius_km(starts.transcription.trajectory(solution, 0.0).sample()).min()
        if solution.success and tightest < 0.98 * radius_km:
            return solution
        seen.append((offset, solution.ipopt_status, round(float(tightest), 3)))
    pytest.fail(f"no start breaks the turn limit between points, nothing to repair: {seen}")


def test_the_repair_tightens_a_turn_that_broke_the_limit_between_points() -> None:
    """The one-radar reversal's second leg (W -> C) from a start that turns too tight.

    Repaired (points added where the 0.5 s check found the breach, re-solved from the solution)
    it keeps 98 % of the minimum radius on the 1 s samples, at no more than 1 % more cost.
    """
    starts = _reversal_leg("one radar", 1)
    strategy, transcription = starts.strategy, starts.transcription
    radius_km = starts.scenario.vehicle.min_turn_radius_km

    unrepaired = _breaking_solve(starts)
    repaired = strategy.repair(unrepaired)
    after = _circumradius_km(transcription.trajectory(repaired, 0.0).sample()).min()
    assert repaired.success and repaired.limit_rounds >= 1 and repaired.added_limit_tau
    assert after >= 0.98 * radius_km, after
    assert repaired.cost <= unrepaired.cost * 1.01
    assert repaired.iterations > unrepaired.iterations  # the rounds are counted


def test_the_repair_bounds_each_breach_on_both_sides_of_its_peak() -> None:
    """A point at the peak alone lets the re-solve slide the excess to between it and the next.

    The two-radar reversal's first leg (A -> W) from a bow that breaks the turn limit once (at
    -40 km 1.5 s before W where CI ran; on another machine -40 km broke it three times and -50
    km once): the repair's points are its peak and :data:`BREACH_SPREAD_S` either side of it,
    inside the leg (the one after W falls on W).
    """
    starts = _reversal_leg("two radars", 0)
    transcription, problem = starts.transcription, starts.strategy.problem
    solutions = (starts.strategy.solve(offset) for offset in (-40.0, -50.0, -60.0, -30.0))
    solution = next(
        (s for s in solutions if breach_tau(transcription, s, problem, 24).size == 3), None
    )
    assert solution is not None, "no bow breaks the turn limit exactly once"
    final_s = solution.final_time_s
    # The peak, found independently: the tightest circumradius of positions 0.5 s apart.
    samples = transcription.trajectory(solution, 0.0).sample(CHECK_SPACING_S)
    radius = _circumradius_km(samples)
    assert radius.min() < 0.99 * starts.scenario.vehicle.min_turn_radius_km, radius.min()
    peak_s = float(samples.t_s[1 + int(np.argmin(radius))])
    tau = breach_tau(transcription, solution, problem, most=24)
    assert np.all((tau > 0.0) & (tau <= 1.0))
    expected_s = sorted({min(peak_s + d, final_s) for d in BREACH_SPREAD_S})
    assert len(expected_s) == len(BREACH_SPREAD_S) == tau.size, tau * final_s
    np.testing.assert_allclose(tau * final_s, expected_s, atol=2 * CHECK_SPACING_S)
    assert tau.min() * final_s < peak_s - 1.0 and tau.max() * final_s > peak_s + 1.0
    # With room for fewer points than a whole set, the peak comes first.
    [only] = breach_tau(transcription, solution, problem, most=1) * final_s
    assert only == pytest.approx(peak_s, abs=2 * CHECK_SPACING_S)


def test_one_optimum_reached_from_two_starts_is_repaired_once() -> None:
    """A re-plan's warm start and the bow on its side often converge to the same solve.

    The two-radar reversal's first leg from a bow whose repair raises its cost (-40 km where CI
    ran, -50 km on another machine), solved twice: the optimum is repaired once (its straight
    start's optimum is another). Where the repair raises the cost, the unrepaired twin is the
    next candidate: without the check it would be repaired again.
    """
    scenario = reversal_scenario(REVERSAL_RADARS["two radars"])
    boundary = leg_boundary(scenario, 0, None)
    indices = relevant_radars(scenario, boundary)
    starts = LegStarts(scenario, boundary, 0.0, indices, LegReferences.of(scenario, boundary, 0.0))

    def raised_by_repair(offset_km: float) -> bool:
        solved = starts.candidate(offset_km, starts.strategy.solve(offset_km))
        return starts.repair(solved).flight.cost > solved.flight.cost

    offset = next((o for o in (-40.0, -50.0, -60.0) if raised_by_repair(o)), None)
    assert offset is not None, "no bow's repair raises its cost: the check cannot be seen"
    twice = [starts.candidate(offset, starts.strategy.solve(offset)) for _ in range(2)]
    other = starts.candidate(0.0, starts.strategy.solve(0.0))
    assert not same_solve(twice[0], other)
    assert same_solve(*twice)
    repaired: list[Candidate] = []

    def repair(candidate: Candidate) -> Candidate:
        repaired.append(candidate)
        return starts.repair(candidate)

    chosen, by_id = choose_within_limits(twice, repair)
    assert len(repaired) == 1 and list(by_id) == [id(repaired[0])]
    assert chosen is by_id[id(repaired[0])] and chosen.within_limits
    # The repair raised the cost above the unrepaired twin's: without the check, it is next.
    assert chosen.flight.cost > max(c.flight.cost for c in twice)


def test_a_warm_repair_keeps_the_limits_at_the_same_cost() -> None:
    """``solver.warm_repair`` (re-plans): the same repair from the primal-dual point.

    The one-radar reversal's second leg from a start that turns too tight, repaired both ways
    from the same solve: both keep 98 % of the minimum radius on the 1 s samples at costs
    within 1 % of each other. In iterations the warm one took 39 against 85 where CI ran; on
    an AMD EPYC (2026-12-21) 30-39 against 31-42 from four such starts, no gain: so the
    iterations are not asserted.
    """
    starts = _reversal_leg("one radar", 1)
    transcription, problem = starts.transcription, starts.strategy.problem
    radius_km = starts.scenario.vehicle.min_turn_radius_km
    unrepaired = _breaking_solve(starts)
    assert not problem.solver.warm_repair
    warm_problem = replace(problem, solver=problem.solver.model_copy(update={"warm_repair": True}))
    cold = repair_limits(transcription, problem, unrepaired)
    warm = repair_limits(transcription, warm_problem, unrepaired)
    for repaired in (cold, warm):
        assert repaired.success and repaired.limit_rounds >= 1
        radius = _circumradius_km(transcription.trajectory(repaired, 0.0).sample()).min()
        assert radius >= 0.98 * radius_km, radius
    assert warm.cost == pytest.approx(cold.cost, rel=0.01)


def test_multipliers_carry_over_to_the_repair_shape_block_by_block() -> None:
    """A solve's constraint multipliers on the repair shape: the added slots' rows start at 0."""
    starts = _reversal_leg("one radar", 0)
    plain = starts.transcription.leg_nlp
    repair = transcription_for(replace(starts.transcription.shape, added_limit_points=6)).leg_nlp
    lam_g = np.arange(1.0, plain.n_g + 1.0)
    carried = repair.multipliers_from(plain, lam_g)
    assert carried.size == repair.n_g > plain.n_g
    added = [row for row, _ in repair.rows if row not in dict(plain.rows)]
    assert added == [Row.ADDED_SPEED, Row.ADDED_CURVATURE]
    offsets, k = {}, 0  # where each block starts in the source's multipliers
    for row, n in plain.rows:
        offsets[row], k = k, k + n
    at = 0
    for row, n in repair.rows:
        block = carried[at : at + n]
        if row in offsets:
            np.testing.assert_array_equal(block, lam_g[offsets[row] : offsets[row] + n])
        else:
            assert n == 6 and np.all(block == 0.0), row
        at += n
