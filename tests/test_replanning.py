"""Re-planning in flight: updates, the predicted handover state, and the re-planned remainder.

The remainder is checked on the reference evaluator (the tables), against the plan in force
scored under the same new threats, and on its 1 s samples against the vehicle's limits; kept
legs against the plan in force's own samples.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from planner.document import PlanDocument
from planner.handover import (
    HandoverError,
    first_leg_ahead,
    plan_offset_km,
    point_beside,
    predict_handover,
)
from planner.joins import EXACT_JOIN_HEADING_DEG, EXACT_JOIN_RADIUS_KM
from planner.leg.guesses import rescaled
from planner.leg.problem import LegBoundary, LegShape
from planner.leg.transcription import transcription_for
from planner.mission import MissionPlan
from planner.replanning import Replan, replan
from planner.updates import MissionUpdate, UpdateError, apply_update, read_update

#: The fig9 pop-up case measured for the README: a radar 12 km left of the planned track at
#: 1150 s (leg T1 -> W2), the handover at 905 s.
POPUP_TIME_S, POPUP_SIDE_KM, HANDOVER_S = 1150.0, -12.0, 905.0


@pytest.fixture(scope="module")
def fig9_document(fig9_plan: MissionPlan) -> PlanDocument:
    return fig9_plan.to_document()


def _replanned(plan: PlanDocument, document: object, handover_s: float) -> Replan:
    update = read_update(document)
    handover = predict_handover(plan, handover_s)
    scenario = apply_update(plan.scenario, update, handover.leg + 1)
    return replan(plan, scenario, update, handover)


@pytest.fixture(scope="module")
def popup(fig9_document: PlanDocument) -> Replan:
    north, east = point_beside(fig9_document, POPUP_TIME_S, POPUP_SIDE_KM)
    return _replanned(
        fig9_document,
        {"add_radars": [{"name": "R4", "north_km": north, "east_km": east}]},
        HANDOVER_S,
    )


def test_update_errors_name_the_field_and_the_value(fig9_document: PlanDocument) -> None:
    scenario = fig9_document.scenario
    r9, r1, w1 = ({"name": name, "north_km": 1, "east_km": 2} for name in ("R9", "R1", "W1"))
    cases: list[tuple[object, int, str]] = [
        ({"add_radar": []}, 0, "add_radar"),
        ({}, 0, "expected at least one of add_radars"),
        ({"move_radars": [r9]}, 0, "move_radars[0].name: got 'R9'"),
        ({"add_radars": [r1]}, 0, "add_radars[0].name: got 'R1'"),
        ({"add_radars": [{"north_km": 1, "east_km": 2}]}, 0, "add_radars[0].name"),
        ({"move_waypoints": [w1]}, 3, "move_waypoints[0].name: got 'W1'"),
        ({"remove_waypoints": ["T1"]}, 3, "remove_waypoints[0]: got 'T1'"),
        ({"remove_radars": ["R2", "R2"]}, 0, "remove_radars[1]: got 'R2' a second time"),
        ({"add_radars": [{"name": "R4", "north_km": 1e9, "east_km": 2}]}, 0, "north_km"),
    ]  # fmt: skip
    for document, first_ahead, expected in cases:
        with pytest.raises(UpdateError) as raised:
            apply_update(scenario, read_update(document), first_ahead)
        assert expected in str(raised.value), (document, str(raised.value))
    names = [p.name for p in scenario.route]
    ahead = names[3:]
    with pytest.raises(UpdateError, match="at least one route point ahead"):
        apply_update(scenario, read_update({"remove_waypoints": ahead}), 3)
    # A moved waypoint onto the one before it makes an invalid route: refused, named.
    w2 = scenario.route[3]
    with pytest.raises(UpdateError, match=r"route\[4\]"):
        apply_update(
            scenario,
            read_update(
                {"move_waypoints": [{"name": "T2", "north_km": w2.north_km, "east_km": w2.east_km}]}
            ),
            3,
        )


def test_apply_update_changes_what_it_names_and_nothing_else(fig9_document: PlanDocument) -> None:
    scenario = fig9_document.scenario
    update = MissionUpdate.model_validate(
        {
            "add_radars": [{"name": "R4", "north_km": 60, "east_km": 80}],
            "remove_radars": ["R2"],
            "move_radars": [{"name": "R3", "north_km": 190, "east_km": -110}],
            "move_waypoints": [{"name": "W2", "north_km": 95, "east_km": 30}],
        }
    )
    changed = apply_update(scenario, update, 3)
    radars = {r.name: r for r in changed.radars}
    assert sorted(radars) == ["R1", "R3", "R4"]
    assert (radars["R3"].north_km, radars["R3"].east_km) == (190, -110)
    assert radars["R3"].engagement_radius_km == scenario.radars[2].engagement_radius_km
    assert (radars["R4"].north_km, radars["R4"].east_km) == (60, 80)
    assert radars["R1"] == scenario.radars[0]
    moved = next(p for p in changed.route if p.name == "W2")
    assert (moved.north_km, moved.east_km) == (95, 30)
    assert [p.name for p in changed.route] == [p.name for p in scenario.route]
    assert [p for p in changed.route if p.name != "W2"] == [
        p for p in scenario.route if p.name != "W2"
    ]
    assert changed.solver == scenario.solver and changed.vehicle == scenario.vehicle


def test_handover_state_is_the_plan_at_that_time_shifted_by_the_offset(
    fig9_document: PlanDocument,
) -> None:
    leg = fig9_document.legs[2]
    samples = leg.track()
    i = 150
    t_s = float(samples.t_s[i])
    state = predict_handover(fig9_document, t_s)
    assert state.leg == 2 and state.time_s == t_s
    # Against the 1 s samples (the spline's own, so they agree to rounding at a sample time).
    assert state.position_km == pytest.approx((samples.north_km[i], samples.east_km[i]), abs=1e-9)
    assert state.velocity_km_s == pytest.approx(
        (samples.velocity_north_km_s[i], samples.velocity_east_km_s[i]), abs=1e-9
    )
    # The velocity is the position's derivative (central differences of the spline, 1e-3 s).
    trajectory = leg.leg_trajectory()
    ahead, behind = trajectory.position_km(t_s + 1e-3), trajectory.position_km(t_s - 1e-3)
    assert state.velocity_km_s == pytest.approx(tuple((ahead - behind) / 2e-3), rel=1e-6)
    offset = plan_offset_km(
        fig9_document, t_s, (state.position_km[0] + 0.1, state.position_km[1] - 0.2)
    )
    assert offset == pytest.approx((0.1, -0.2), abs=1e-12)
    drifted = predict_handover(fig9_document, t_s, offset)
    assert drifted.position_km == pytest.approx(
        (state.position_km[0] + 0.1, state.position_km[1] - 0.2), abs=1e-12
    )
    assert drifted.velocity_km_s == state.velocity_km_s
    end = float(fig9_document.legs[-1].samples.t_s[-1])
    for outside in (-1.0, end):
        with pytest.raises(HandoverError, match="handover time_s"):
            predict_handover(fig9_document, outside)
    # What an update may change: the legs not yet begun, from now or from a handover.
    assert first_leg_ahead(fig9_document, t_s) == state.first_leg_ahead == 3
    assert first_leg_ahead(fig9_document, -1.0) == 0
    assert first_leg_ahead(fig9_document, end) == len(fig9_document.legs)


def test_popup_radar_is_avoided_from_the_handover_on(
    fig9_document: PlanDocument, popup: Replan
) -> None:
    """The README's case: exposure to the new radar 91 % lower, the rest of the plan kept."""
    assert popup.accepted, popup.reason
    assert popup.replanned[0] == 2 and popup.splice_time_s == HANDOVER_S
    new_radar = len(popup.document.scenario.radars) - 1
    assert popup.old_remainder is not None
    before = popup.old_remainder.radars[new_radar].expected_detections
    after = popup.remainder.radars[new_radar].expected_detections
    assert after <= 0.2 * before, (after, before)  # measured 16.8 against 179.7
    assert popup.remainder_cost < popup.old_remainder_cost  # type: ignore[operator]
    legs = popup.document.legs
    # Up to the handover the leg in force is the plan's; from it, the predicted state.
    old, new = fig9_document.legs[2].track(), legs[2].track()
    before_handover = old.t_s < HANDOVER_S
    np.testing.assert_array_equal(
        new.north_km[: before_handover.sum()], old.north_km[before_handover]
    )
    start = int(before_handover.sum())
    assert new.t_s[start] == HANDOVER_S
    assert (new.north_km[start], new.east_km[start]) == popup.handover.position_km
    assert new.velocity_north_km_s[start] == pytest.approx(
        popup.handover.velocity_km_s[0], rel=2e-3
    )
    # Flyable on the 1 s samples through the splice and the join.
    for leg in legs[2:]:
        assert leg.metrics.limits is not None and leg.metrics.limits.holds(), leg.index
    # The kept legs fly as planned, only later or earlier; the join exact (it was 50 m and 2
    # degrees off before the warm second solve).
    last_replanned = popup.replanned[-1]
    kept = [j for j in popup.kept if j > last_replanned]
    assert kept and kept[0] == last_replanned + 1
    joined, first_kept = legs[last_replanned].track(), legs[kept[0]].track()
    gap = math.dist(
        (joined.north_km[-1], joined.east_km[-1]), (first_kept.north_km[0], first_kept.east_km[0])
    )
    assert gap <= 2 * EXACT_JOIN_RADIUS_KM
    assert first_kept.t_s[0] == joined.t_s[-1]  # flown on from the re-planned leg's end
    turn = math.remainder(float(joined.heading_rad[-1] - first_kept.heading_rad[0]), 2 * math.pi)
    assert math.degrees(abs(turn)) <= 2 * EXACT_JOIN_HEADING_DEG
    for j in kept:
        was, now = fig9_document.legs[j].track(), legs[j].track()
        np.testing.assert_array_equal(now.north_km, was.north_km)
        np.testing.assert_allclose(np.diff(now.t_s), np.diff(was.t_s), atol=1e-9)


#: A state at which the starts beside the pop-up converged through its zone (CasADi 3.8,
#: IPOPT 3.14): handover 907.081 s, 21.957 m south and 5.813 m west of the plan. Found in a
#: seeded sweep of 40 states (903-912 s, offsets within 30 m), the only one of them; the
#: basins change with metres, and with the plan in force (the one before, 909 s, 28.748 m
#: south, 9.283 m west, was found for fig9's plan before the straightened start's finer limit
#: points, 2026-12-24).
THROUGH_ZONE_HANDOVER_S, THROUGH_ZONE_OFFSET_KM = 907.081, (-0.021957, -0.005813)


def test_a_leg_whose_starts_all_enter_the_new_zone_gets_a_start_around_it(
    fig9_document: PlanDocument,
) -> None:
    north, east = point_beside(fig9_document, POPUP_TIME_S, POPUP_SIDE_KM)
    update = read_update({"add_radars": [{"name": "R4", "north_km": north, "east_km": east}]})
    handover = predict_handover(fig9_document, THROUGH_ZONE_HANDOVER_S, THROUGH_ZONE_OFFSET_KM)
    scenario = apply_update(fig9_document.scenario, update, handover.first_leg_ahead)
    result = replan(fig9_document, scenario, update, handover)
    assert result.accepted, result.reason
    r4 = len(scenario.radars) - 1
    leg = result.document.legs[2]
    lines = [a.line() for a in leg.attempts]
    # The bows and the warm start converged through R4's zone (438.0k and 431.7k on the tables
    # when measured, the other bow infeasible); the start around it found the way round (13.3k,
    # R4 not seen).
    others = [
        a for a in leg.attempts if a.start != "around" and a.ipopt_status == "Solve_Succeeded"
    ]
    assert others and all((a.reference_cost or 0.0) > 100_000 for a in others), (
        f"this state no longer exercises the start around the zone: {lines}"
    )
    assert [a.start for a in leg.attempts][-1] == "around", lines
    assert result.remainder.radars[r4].expected_detections < 0.5, lines
    assert leg.metrics.limits is not None and leg.metrics.limits.holds()


def test_a_radar_removed_ahead_shortens_the_remainder(fig9_document: PlanDocument) -> None:
    """R2 guards T2; without it the legs around T2 fly straighter, in less time.

    Both remainders are scored without R2 (the old one's exposure to it no longer counts), so
    the gain is the time: measured 1353.7 s -> 1312.8 s, T2's two legs re-planned and W3 -> T3
    kept. T2 -> W3 ends on W3 -> T3's start: a leg joining the kept one is never judged to fly
    straight (that flight joins nothing). Before that (2026-12-24) T2 -> W3 flew straight, W3 ->
    T3 was re-planned from the new arrival, 2.6k dearer than the plan in force's, and the
    re-plan was rejected.
    """
    result = _replanned(fig9_document, {"remove_radars": ["R2"]}, 1400.0)
    assert result.accepted, result.reason
    assert result.old_remainder is not None and result.old_remainder_cost is not None
    assert result.remainder.mission_time_s < result.old_remainder.mission_time_s - 30.0
    assert result.remainder_cost < result.old_remainder_cost - 30.0
    assert result.replanned == [3, 4] and result.kept[-2:] == [5, 6], result.reason


def test_a_waypoint_moved_ahead_is_reached(fig9_document: PlanDocument) -> None:
    result = _replanned(
        fig9_document, {"move_waypoints": [{"name": "W3", "north_km": 185, "east_km": -55}]}, 1400.0
    )
    assert result.accepted, result.reason
    assert result.old_remainder is None  # the plan in force no longer flies the route
    w3 = next(j for j, p in enumerate(result.document.scenario.route) if p.name == "W3")
    leg = result.document.legs[w3 - 1].track()
    reach_km = result.document.scenario.solver.final_radius_km
    assert math.dist((leg.north_km[-1], leg.east_km[-1]), (185.0, -55.0)) <= reach_km * 1.01
    assert w3 - 1 in result.replanned and w3 in result.replanned


def test_an_update_far_from_every_leg_changes_nothing(fig9_document: PlanDocument) -> None:
    result = _replanned(
        fig9_document, {"add_radars": [{"name": "far", "north_km": -400, "east_km": 400}]}, 905.0
    )
    assert not result.accepted and "reaches no leg" in result.reason
    assert result.replanned == [] and result.timings.solve_s < 0.5
    assert [leg.track().north_km.tolist() for leg in result.document.legs] == [
        leg.track().north_km.tolist() for leg in fig9_document.legs
    ]


def test_a_radar_moved_a_little_is_replanned_from_the_warm_starts_alone(
    fig9_document: PlanDocument,
) -> None:
    """R2 moved 0.42 km: the legs whose corridor holds it are re-solved, each from a warm start.

    The zones overlap where they were, so the old basins are the right ones: no bows (they made
    the re-plan 1.46 s where the warm starts alone take 0.58 s, measured). T2 -> W3 ends on the
    kept W3 -> T3's start, exactly (before 2026-12-24 it flew straight, which joins nothing, and
    W3 -> T3 was re-planned too).
    """
    stored = PlanDocument.model_validate_json(fig9_document.model_dump_json())
    move = {"move_radars": [{"name": "R2", "north_km": 200.3, "east_km": 50.3}]}
    result = _replanned(stored, move, 1400.0)
    assert result.accepted, result.reason
    assert result.replanned == [3, 4] and result.from_scratch == []
    assert result.kept[-2:] == [5, 6]
    starts = {j: [a.start for a in result.document.legs[j].attempts] for j in result.replanned}
    assert starts == {3: ["previous"], 4: ["previous"]}
    end, kept = result.document.legs[4].track(), result.document.legs[5].track()
    gap_km = math.dist((end.north_km[-1], end.east_km[-1]), (kept.north_km[0], kept.east_km[0]))
    assert gap_km <= 2 * EXACT_JOIN_RADIUS_KM
    heading_deg = math.degrees(
        abs(math.remainder(kept.heading_rad[0] - end.heading_rad[-1], math.tau))
    )
    assert heading_deg <= EXACT_JOIN_HEADING_DEG + 0.05
    assert result.old_remainder_cost is not None
    assert result.remainder_cost <= result.old_remainder_cost * (1 + 1e-3)


def test_a_leg_the_change_hardly_moves_resumes_from_its_solve(fig9_document: PlanDocument) -> None:
    """R3 moved 0.42 km, handed over at 1800 s: W3 -> T3 resumes from its solve's primal-dual
    point, read back from the plan's JSON as the service stores it (12 iterations measured);
    the leg cut at the handover has no solve to resume and starts from its old track's fit,
    and so does W3 -> T3 without the solver state (a document written before it was kept)."""
    stored = PlanDocument.model_validate_json(fig9_document.model_dump_json())
    r3 = next(r for r in stored.scenario.radars if r.name == "R3")
    move = {
        "move_radars": [{"name": "R3", "north_km": r3.north_km + 0.3, "east_km": r3.east_km + 0.3}]
    }
    result = _replanned(stored, move, 1800.0)
    assert result.accepted, result.reason
    assert result.replanned[:2] == [4, 5]
    legs = result.document.legs
    assert [a.start for a in legs[4].attempts] == ["previous"]
    assert [a.start for a in legs[5].attempts] == ["previous_solve"]
    assert legs[5].attempts[0].iterations <= 20
    bare = stored.model_copy(
        update={"legs": [leg.model_copy(update={"solve_state": None}) for leg in stored.legs]}
    )
    assert [a.start for a in _replanned(bare, move, 1800.0).document.legs[5].attempts] == [
        "previous"
    ]


def test_a_solve_rescaled_to_moved_ends_is_the_same_flight(fig9_plan: MissionPlan) -> None:
    """The unknowns are positions over the leg's length from its start: moved ends rescale them.

    Checked on fig9's W3 -> T3 solve, its ends moved 0.3 and 0.5 km: the coefficients, the
    lifted positions and tau-velocities in km, and T, agree with the solve's to 1e-9.
    """
    leg = fig9_plan.legs[5]
    solution = leg.solution
    assert solution is not None and solution.added_limit_tau
    shape = LegShape.of(
        len(leg.modelled_radars), fig9_plan.scenario.solver, fig9_plan.scenario.guidance,
        fig9_plan.scenario.objective, fig9_plan.scenario.temporal,
    )  # fmt: skip
    nlp = transcription_for(dataclasses.replace(shape, added_limit_points=24)).leg_nlp
    (n0, e0), (n1, e1) = solution.start_km, solution.end_km
    moved = LegBoundary((n0 + 0.3, e0 - 0.1), (n1 - 0.2, e1 + 0.5), (0.0, 1.0))
    x = rescaled(nlp, solution, moved)
    layout = nlp.variables
    old_length = math.dist(solution.start_km, solution.end_km)
    for part, start_old, start_new in ((layout.north, n0, n0 + 0.3), (layout.east, e0, e0 - 0.1)):
        absolute = start_new + moved.length_km * x[part]
        assert np.allclose(absolute, start_old + old_length * solution.x[part], atol=1e-9)
    lifted_old = solution.x[layout.lifted].reshape(4, -1, order="F")
    lifted_new = x[layout.lifted].reshape(4, -1, order="F")
    starts_old, starts_new = np.array([[n0], [e0]]), np.array([[n0 + 0.3], [e0 - 0.1]])
    assert np.allclose(
        starts_new + moved.length_km * lifted_new[:2],
        starts_old + old_length * lifted_old[:2], atol=1e-9,
    )  # fmt: skip
    assert np.allclose(moved.length_km * lifted_new[2:], old_length * lifted_old[2:], atol=1e-9)
    assert moved.length_km * x[layout.theta] == pytest.approx(
        old_length * solution.x[layout.theta], rel=1e-12
    )
    assert not np.allclose(x, solution.x)  # the rescale did something


def test_a_leg_that_starts_inside_a_new_zone_is_replanned_from_its_warm_start_alone(
    fig9_document: PlanDocument,
) -> None:
    """R4 12 km left of the track at 1168 s: W2 lies 38.6 km from it, inside its 40 km zone.

    T1 -> W2 passes 12 km from R4 and needs the bows around it; W2 -> T2 is in the zone only
    near W2, as any start of it is, so it is re-solved from its old track alone (all four
    starts took 1.34-2.26 s for the re-plan, the warm start alone 1.0-1.25 s; the bows' best
    was at most 0.3 % cheaper, measured on the three such bench cases).
    """
    north, east = point_beside(fig9_document, 1168.0, -12.0)
    radar = {"name": "R4", "north_km": north, "east_km": east}
    w2 = next(p for p in fig9_document.scenario.route if p.name == "W2")
    assert 38.0 < math.dist((north, east), (w2.north_km, w2.east_km)) < 40.0
    result = _replanned(fig9_document, {"add_radars": [radar]}, 940.0)
    assert result.accepted, result.reason
    assert result.replanned[:2] == [2, 3]
    # The warm start and the bow to either side (no straight start: the warm one stands in).
    assert [a.start for a in result.document.legs[2].attempts] == ["previous", "bowed", "bowed"]
    assert [a.start for a in result.document.legs[3].attempts] == ["previous"]
    assert result.old_remainder is not None
    before = result.old_remainder.radars[-1].expected_detections
    after = result.remainder.radars[-1].expected_detections
    assert after <= 0.15 * before, (after, before)  # measured 14.6 against 141.8


def test_a_leg_rebowed_around_a_popup_joins_the_kept_leg_after_it_exactly(
    fig9_document: PlanDocument,
) -> None:
    """R4 12 km right of the track at 1100 s, handed over at 890 s: only T1 -> W2 is re-planned.

    Its bows around R4 are solved to the loose join (50 m, 2 degrees: the optimum sat on it,
    49.8 m and 2.0 degrees off W2 -> T2's start, a corner the waypoints could not turn), then
    once more, warm, to the exact one; R4 unseen either way (0.0 expected detections measured).
    """
    north, east = point_beside(fig9_document, 1100.0, 12.0)
    radar = {"name": "R4", "north_km": north, "east_km": east}
    result = _replanned(fig9_document, {"add_radars": [radar]}, 890.0)
    assert result.accepted, result.reason
    assert result.replanned == [2] and result.kept[-4:] == [3, 4, 5, 6]
    leg = result.document.legs[2]
    end, kept = leg.track(), result.document.legs[3].track()
    gap_km = math.dist((end.north_km[-1], end.east_km[-1]), (kept.north_km[0], kept.east_km[0]))
    turn = math.remainder(float(end.heading_rad[-1] - kept.heading_rad[0]), 2 * math.pi)
    assert gap_km <= 2 * EXACT_JOIN_RADIUS_KM, gap_km
    assert math.degrees(abs(turn)) <= 2 * EXACT_JOIN_HEADING_DEG
    assert [a.start for a in leg.attempts][-1] == "joined", [a.line() for a in leg.attempts]
    assert result.remainder.radars[-1].expected_detections < 0.5
    assert leg.metrics.limits is not None and leg.metrics.limits.holds()
