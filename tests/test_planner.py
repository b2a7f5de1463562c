"""The leg solver on the paper's experiments, checked from the 1 s samples and the tables."""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numdifftools as nd
import numpy as np
import pytest

from planner.evaluation import detection_profile
from planner.geometry import radar_geometry
from planner.leg.detection_cost import ZONE_EDGE_WIDTH_KM
from planner.leg.nlp import EVENT_EDGE_WIDTH_TAU
from planner.leg.planning import plan_leg
from planner.leg.problem import LegProblem, LegShape
from planner.leg.transcription import LegTranscription
from planner.mission import MissionPlan, leg_boundary, plan_mission
from planner.scenario import Scenario, load_scenario
from planner.track import TrackSamples


def _kinematics_from_positions(samples: TrackSamples) -> tuple[np.ndarray, np.ndarray]:
    """Speed from position differences and curvature from the circle through three consecutive
    samples: independent of the solver's derivatives."""
    p = np.column_stack([samples.north_km, samples.east_km])
    t = samples.t_s
    speed = np.hypot(*np.diff(p, axis=0).T) / np.diff(t)
    a, b, c = p[:-2], p[1:-1], p[2:]
    ab, bc, ca_ = (np.hypot(*(y - x).T) for x, y in ((a, b), (b, c), (c, a)))
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    curvature = 2 * cross / (ab * bc * ca_)  # 1 / circumradius
    return speed, curvature


@pytest.mark.parametrize("name", ["fig7_plan", "fig8_plan"])
def test_two_radar_experiments_avoid_the_zones(name: str, request: pytest.FixtureRequest) -> None:
    plan: MissionPlan = request.getfixturevalue(name)
    assert plan.succeeded, [leg.status for leg in plan.legs]
    for radar in plan.metrics.radars:
        assert radar.closest_horizontal_km >= 40.0
    # The straight line crosses the zones (fig7: both, fig8: R2's) and is detected for sure.
    crossed = [r.time_in_zone_s > 0 for r in plan.straight_line_metrics.radars]
    assert crossed == ([True, True] if name == "fig7_plan" else [False, True])
    assert plan.straight_line_metrics.detection_probability > 0.99
    assert plan.metrics.detection_probability < 1e-3


@pytest.mark.parametrize("name", ["fig7_plan", "fig8_plan"])
def test_speed_and_turn_limits_hold_on_the_samples(
    name: str, request: pytest.FixtureRequest
) -> None:
    plan: MissionPlan = request.getfixturevalue(name)
    vehicle = plan.scenario.vehicle
    speed, curvature = _kinematics_from_positions(plan.samples)
    # Constraints are imposed at the collocation points; between them the spline may exceed a
    # bound by a little: 0.5 % on speed, 2 % on curvature.
    assert speed.max() <= vehicle.speed_max_km_s * 1.005
    assert speed.min() >= vehicle.speed_min_km_s * 0.995
    assert curvature.max() <= 1.02 / vehicle.min_turn_radius_km


def test_leg_without_radars_is_the_straight_line_at_top_speed() -> None:
    document: dict[str, Any] = load_scenario("fig7").model_dump()
    document.update(radars=[], objective={"kind": "risk", "time_weight": 1.0, "risk_weight": 0.0})
    document["vehicle"]["initial_heading_deg"] = 45.0  # along the leg
    scenario = Scenario.model_validate(document)
    plan = plan_mission(scenario)
    leg = plan.legs[0]
    length = math.dist((-50, -50), (150, 150)) - scenario.solver.final_radius_km
    assert leg.status == "succeeded"
    assert leg.final_time_s == pytest.approx(length / scenario.vehicle.speed_max_km_s, rel=1e-3)


def test_nlp_derivatives_match_finite_differences() -> None:
    scenario = load_scenario("fig8")
    shape = LegShape.of(
        len(scenario.radars), scenario.solver, scenario.guidance, scenario.objective
    )
    tr = LegTranscription(shape)
    boundary = leg_boundary(scenario, 0, None)
    problem = LegProblem(
        boundary, scenario.vehicle, scenario.radars, scenario.objective, scenario.solver
    )
    par = tr.parameters(problem)
    nlp: dict[str, Any] = tr.nlp
    f = ca.Function("f", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]])
    jac = ca.Function(
        "j",
        [nlp["x"], nlp["p"]],
        [ca.gradient(nlp["f"], nlp["x"]), ca.jacobian(nlp["g"], nlp["x"])],
    )
    x0 = tr.guess(boundary, 30.0) + np.random.default_rng(5).normal(0, 0.01, tr.n_x)
    grad, jac_g = (np.asarray(v) for v in jac(x0, par))
    fd_grad = nd.Gradient(lambda x: float(f(x, par)[0]))(x0)
    np.testing.assert_allclose(grad.ravel(), fd_grad, rtol=1e-5, atol=1e-7)
    rows = np.random.default_rng(6).choice(tr.n_g, 25, replace=False)
    fd_jac = nd.Jacobian(lambda x: np.asarray(f(x, par)[1]).ravel()[rows])(x0)
    np.testing.assert_allclose(jac_g[rows], fd_jac, rtol=1e-5, atol=1e-7)


def test_fig9_enters_zones_nose_in_and_leaves_tail_in(fig9_plan: MissionPlan) -> None:
    """Sec. V: targets inside zones are reached 'nose-in for entry and tail-in for exit'."""
    plan = fig9_plan
    scenario = plan.scenario
    assert all(leg.ipopt_status == "Solve_Succeeded" for leg in plan.legs)
    assert plan.succeeded, [leg.status for leg in plan.legs]
    samples = plan.samples
    crossings = 0
    for radar in scenario.radars:
        geo = radar_geometry(
            samples.north_km, samples.east_km, scenario.vehicle.altitude_km,
            samples.velocity_north_km_s, samples.velocity_east_km_s,
            radar.north_km, radar.east_km, radar.up_km,
        )  # fmt: skip
        inside = geo.horizontal_range_km <= radar.engagement_radius_km
        for i in np.flatnonzero(np.diff(inside.astype(int))):
            crossings += 1
            if inside[i + 1]:
                assert abs(np.degrees(geo.azimuth_rad[i + 1])) <= 30.0
            else:
                assert abs(np.degrees(geo.azimuth_rad[i])) >= 150.0
    # In and out of R1 and R2, into R3 to T3, and out of it to the final loiter clear of zones.
    assert crossings == 6
    # Detection: fewer expected detecting scans and less time in zones than the straight route.
    assert plan.metrics.expected_detections < 0.5 * plan.straight_line_metrics.expected_detections
    assert plan.metrics.time_in_zones_s < 0.5 * plan.straight_line_metrics.time_in_zones_s


def test_temporal_events_are_consistent_decision_variables() -> None:
    """With temporal events on, the event durations fill the leg, low-PND periods respect their
    bound, and the NLP's derivatives with respect to them match finite differences."""
    document: dict[str, Any] = load_scenario("fig8").model_dump()
    document["temporal"] = {"enabled": True, "low_pnd_max_fraction": 0.15}
    scenario = Scenario.model_validate(document)
    plan = plan_mission(scenario)
    leg = plan.legs[0]
    assert leg.ipopt_status == "Solve_Succeeded"
    events = leg.solution.event_times_s if leg.solution is not None else np.zeros(0)
    assert events.size == 6 and events[0] == 0.0 and np.all(np.diff(events) >= -1e-9)
    durations = np.diff(np.concatenate([events, [leg.final_time_s]]))
    assert durations.sum() == pytest.approx(leg.final_time_s, rel=1e-6)
    assert np.all(durations[1::2] <= 0.15 * leg.final_time_s * (1 + 1e-6))
    assert min(r.closest_horizontal_km for r in plan.metrics.radars) >= 40.0

    shape = LegShape.of(
        len(scenario.radars), scenario.solver, scenario.guidance, scenario.objective,
        scenario.temporal,
    )  # fmt: skip
    tr = LegTranscription(shape)
    boundary = leg_boundary(scenario, 0, None)
    problem = LegProblem(
        boundary, scenario.vehicle, scenario.radars, scenario.objective, scenario.solver,
        scenario.temporal,
    )  # fmt: skip
    par = tr.parameters(problem)
    nlp: dict[str, Any] = tr.nlp
    g = ca.Function("g", [nlp["x"], nlp["p"]], [nlp["g"]])
    jac = ca.Function("j", [nlp["x"], nlp["p"]], [ca.jacobian(nlp["g"], nlp["x"])])
    x0 = tr.guess(boundary, 30.0)
    columns = tr.leg_nlp.variables.events
    assert columns.stop - columns.start == 6
    exact = np.asarray(jac(x0, par))[:, columns]

    def constraints_of_events(d: np.ndarray) -> np.ndarray:
        x = x0.copy()
        x[columns] = d
        return np.asarray(g(x, par)).ravel()

    fd = nd.Jacobian(constraints_of_events)(x0[columns])
    np.testing.assert_allclose(exact, fd, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("name", ["fig7_plan", "fig8_plan", "fig9_plan"])
def test_no_leg_scores_worse_than_flying_it_straight(
    name: str, request: pytest.FixtureRequest
) -> None:
    """Every leg flies the better, by the tables, of its optimum and the straight flight from its
    initial heading, and the reported costs are the flown samples' own."""
    plan: MissionPlan = request.getfixturevalue(name)
    for leg in plan.legs:
        assert leg.reference_cost <= leg.turn_then_straight_reference_cost * (1 + 1e-9)
        # The risk objective written out (not recomputed with the planner's own function):
        # W_t T + W_r x the evaluator's expected detecting scans (tests/test_evaluator.py).
        objective = plan.scenario.objective
        assert objective.kind == "risk"
        duration = float(leg.samples.t_s[-1] - leg.samples.t_s[0])
        assert leg.reference_cost == pytest.approx(
            objective.time_weight * duration
            + objective.risk_weight * leg.metrics.expected_detections,
            rel=1e-9,
        )
        assert leg.final_time_s == pytest.approx(leg.samples.t_s[-1] - leg.samples.t_s[0])


def test_temporal_events_hold_the_signature_down_in_high_pnd_periods() -> None:
    """fig9 with six events a leg: every leg converges, and on the tables the signature inside any
    zone stays under the limit in the high-PND periods, the low-PND ones keeping to their share.

    The periods switch by tanh steps EVENT_EDGE_WIDTH_TAU of the leg wide, so a high period holds
    the limit from three step widths inside its ends (tanh(3) = 0.995); a shorter high period
    between two low ones holds nothing, and the two low periods count as one (with its steps)."""
    document: dict[str, Any] = load_scenario("fig9").model_dump()
    document["temporal"] = {"enabled": True}
    scenario = Scenario.model_validate(document)
    plan = plan_mission(scenario)
    # The paper's six legs and the seventh, from T3 (inside R3) to the loiter clear of it.
    assert [leg.ipopt_status for leg in plan.legs] == ["Solve_Succeeded"] * 7
    limit = scenario.temporal.high_pnd_signature_max
    for leg in plan.legs:
        assert leg.status == "succeeded" and leg.solution is not None
        final_time = leg.final_time_s
        bounds = np.concatenate([leg.solution.event_times_s, [final_time]])
        t = leg.samples.t_s - leg.samples.t_s[0]
        period = np.clip(np.searchsorted(bounds, t, side="right") - 1, 0, bounds.size - 2)
        settle = 3 * EVENT_EDGE_WIDTH_TAU * final_time
        # Only the low periods' ends are steps (the leg's start and end are none).
        after_step = (period == 0) | (t >= bounds[period] + settle)
        before_step = (period == bounds.size - 2) | (t <= bounds[period + 1] - settle)
        held = (period % 2 == 0) & after_step & before_step
        if leg.index > 0:
            # The leg starts where and as the previous one ended (maybe in a low-PND period, at
            # the beam): the limit binds from its first free cost point on.
            held &= t >= final_time / (scenario.solver.collocation_points - 1)
        # Stretches not held, merged, stay within the low-PND share (plus one step each side).
        edges = np.flatnonzero(np.diff(np.concatenate([[1], held.astype(int), [1]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            stretch = t[min(b, t.size - 1)] - t[max(a - 1, 0)]
            low_s = scenario.temporal.low_pnd_max_fraction * final_time
            assert stretch <= low_s + 2 * settle + 2 * (t[1] - t[0])
        profile = detection_profile(leg.samples, scenario.radars, scenario.vehicle.altitude_km)
        radius = np.array([[r.engagement_radius_km] for r in scenario.radars])
        # The limit's zone mask rises from 0 at the edge to 1 at ZONE_EDGE_WIDTH_KM inside.
        inside = profile.horizontal_range_km <= radius - ZONE_EDGE_WIDTH_KM
        signature_inside = np.where(inside, profile.signature, 0.0).max(axis=0)
        # The optimiser holds the limit on its smooth model at the cost points; on the tables
        # between them a factor 2 is allowed.
        assert np.all(signature_inside[held] <= 2 * limit), signature_inside[held].max()
    # Targets lie inside zones, so the mission does fly in them, in its low-PND periods.
    assert plan.metrics.time_in_zones_s > 0
    assert plan.metrics.expected_detections < 0.5 * plan.straight_line_metrics.expected_detections


def test_a_leg_the_straight_flight_is_no_option_for_keeps_its_optimised_track(
    fig9_plan: MissionPlan,
) -> None:
    """T2 -> W3 flies straight in fig9's plan: its best solve loses to the flyable straight
    flight on the tables. Where the straight flight is no option (a re-planned leg that must end
    on the kept one) the leg keeps that solve: its own samples, not the straight flight's."""
    leg = fig9_plan.legs[4]
    assert leg.status == "straight_line"
    scenario = fig9_plan.scenario
    before = fig9_plan.legs[3]
    boundary = leg_boundary(scenario, 4, before)
    kept = plan_leg(scenario, 4, boundary, float(before.samples.t_s[-1]), straight_is_option=False)
    assert kept.status == "succeeded"
    best = min(a.reference_cost for a in kept.attempts if a.reference_cost is not None)
    assert kept.reference_cost == pytest.approx(best)
    assert kept.reference_cost > kept.turn_then_straight_reference_cost
    assert kept.reference_cost > leg.reference_cost
    assert kept.metrics.limits is not None and kept.metrics.limits.holds()
