"""The splice of a re-planned remainder into the mission in force, on fig9's own items.

The handover point becomes a waypoint with the seq of the one it replaces, unless it falls
within :data:`MIN_HANDOVER_SEGMENT_M` past the waypoint before it: then that waypoint is the
handover's, so the vehicle never meets a segment a few metres long at the splice.
"""

from __future__ import annotations

import itertools
import math

import pytest

from planner.document import PlanDocument
from planner.handover import plan_offset_km, point_beside, predict_handover
from planner.mission import MissionPlan
from planner.remainder import remainder_plan
from planner.replanning import replan
from planner.updates import apply_update, read_update
from service.live.progress import HANDOVER_SNAP_S, line_position_km, snapped_handover_s
from service.mavlink.conversion import (
    ConversionOptions,
    MissionConversion,
    Waypoint,
    convert_plan,
    waypoint_seqs,
)
from service.mavlink.items import MAV_CMD_NAV_WAYPOINT
from service.mavlink.splice import MIN_HANDOVER_SEGMENT_M, SplicedMission, splice_mission

OPTIONS = ConversionOptions("ardupilot")


def _segments_m(waypoints: list[Waypoint]) -> list[float]:
    return [
        1000.0 * math.dist((a.north_km, a.east_km), (b.north_km, b.east_km))
        for a, b in itertools.pairwise(waypoints)
    ]


def _popup_spliced_at(
    plan: PlanDocument, in_force: MissionConversion, handover_s: float
) -> tuple[MissionConversion, SplicedMission]:
    """A pop-up radar's re-plan from ``handover_s``, as a live mission makes it, spliced.

    The handover state on the waypoint line, the remainder from exactly that point.
    """
    on_line = line_position_km(in_force.waypoints, handover_s)
    handover = predict_handover(plan, handover_s, plan_offset_km(plan, handover_s, on_line))
    north, east = point_beside(plan, 1150.0, -12.0)
    update = read_update({"add_radars": [{"name": "R4", "north_km": north, "east_km": east}]})
    scenario = apply_update(plan.scenario, update, handover.first_leg_ahead)
    result = replan(plan, scenario, update, handover)
    assert result.accepted, result.reason
    remainder = convert_plan(remainder_plan(result.document, handover_s), OPTIONS)
    return remainder, splice_mission(in_force, remainder, handover_s)


@pytest.mark.parametrize("past_m", [0.0, 30.0, 250.0])
def test_a_handover_just_past_a_waypoint_makes_no_short_segment(
    fig9_plan: MissionPlan, past_m: float
) -> None:
    plan = fig9_plan.to_document()
    in_force = convert_plan(plan, OPTIONS)
    segments = _segments_m(in_force.waypoints)
    # A waypoint of leg T1 -> W2 whose next segment is long enough to hand over 250 m past it.
    m = next(
        i for i, (w, length) in enumerate(zip(in_force.waypoints, segments, strict=False))
        if w.t_s > 900.0 and length > 300.0
    )  # fmt: skip
    before, after = in_force.waypoints[m], in_force.waypoints[m + 1]
    handover_s = before.t_s + (after.t_s - before.t_s) * past_m / _segments_m([before, after])[0]
    remainder, spliced = _popup_spliced_at(plan, in_force, handover_s)
    on_line = line_position_km(in_force.waypoints, handover_s)
    start = remainder.waypoints[0]
    assert 1000.0 * math.dist(on_line, (start.north_km, start.east_km)) < 5.0  # on the line

    seqs = waypoint_seqs(spliced.items, "ardupilot")
    assert len(seqs) == len(spliced.waypoints)  # one waypoint per NAV_WAYPOINT item
    assert [it.seq for it in spliced.items] == list(range(len(spliced.items)))
    assert not any(it.current for it in spliced.items)
    item = spliced.items[spliced.handover_seq]
    assert item.command == MAV_CMD_NAV_WAYPOINT
    k = seqs.index(spliced.handover_seq)
    near = _segments_m(spliced.waypoints[k - 2 : k + 3])
    if past_m < MIN_HANDOVER_SEGMENT_M:
        # Waypoint m itself is the handover's, its item unchanged; the remainder's second
        # waypoint comes next.
        assert spliced.handover_seq == waypoint_seqs(in_force.items, "ardupilot")[m]
        assert item == in_force.items[spliced.handover_seq]
        assert spliced.waypoints[k + 1] == remainder.waypoints[1]
        # The vehicle flying to it has the right item already: no set-current (on ArduPlane
        # that would track it afresh from where the aircraft is, a chord of its turn).
        assert spliced.handover_kept
        assert not spliced.needs_set_current(spliced.handover_seq)
    else:
        # The handover point on the segment, with the seq of the waypoint it replaces.
        assert spliced.handover_seq == waypoint_seqs(in_force.items, "ardupilot")[m + 1]
        assert spliced.waypoints[k] == remainder.waypoints[0]
        assert abs(near[1] - past_m) < 1.0, near
        # ArduPilot flies on to the old item at that seq unless it is told it again.
        assert not spliced.handover_kept
        assert spliced.needs_set_current(spliced.handover_seq)
        assert not spliced.needs_set_current(spliced.handover_seq - 1)
    assert min(near) >= MIN_HANDOVER_SEGMENT_M, near


def test_a_handover_on_a_turns_segment_is_reached_with_that_turns_lead(
    fig9_plan: MissionPlan,
) -> None:
    """The handover waypoint's acceptance radius: R tan(dpsi / 2) of the turn it joins (30-255 m).

    The remainder's own conversion gives its first waypoint the 30 m floor (no turn into it);
    spliced mid-segment in fig9's turn about T1, the turn there is the one from the old segment
    onto the remainder's first, and an autopilot that switches 30 m short of it overshoots it.
    """
    plan = fig9_plan.to_document()
    in_force = convert_plan(plan, OPTIONS)
    m = next(i for i, w in enumerate(in_force.waypoints) if w.t_s > 845.0)
    before, after = in_force.waypoints[m], in_force.waypoints[m + 1]
    remainder, spliced = _popup_spliced_at(plan, in_force, 0.5 * (before.t_s + after.t_s))
    assert not spliced.handover_kept
    a, b, c = before, remainder.waypoints[0], remainder.waypoints[1]
    dpsi = math.atan2(c.east_km - b.east_km, c.north_km - b.north_km) - math.atan2(
        b.east_km - a.east_km, b.north_km - a.north_km
    )
    radius_m = 1000.0 * plan.scenario.vehicle.min_turn_radius_km
    lead_m = radius_m * math.tan(abs(math.remainder(dpsi, 2 * math.pi)) / 2)
    assert 30.0 < lead_m < 255.0, (lead_m, math.degrees(dpsi))  # a turn: the floor would not do
    assert remainder.waypoints[0].acceptance_m == 30.0
    assert spliced.items[spliced.handover_seq].param2 == pytest.approx(lead_m, abs=0.05)
    k = waypoint_seqs(spliced.items, "ardupilot").index(spliced.handover_seq)
    assert spliced.waypoints[k].acceptance_m == pytest.approx(lead_m, abs=1e-9)


def test_the_turn_at_a_route_point_after_the_handover_is_bounded_like_any_other(
    fig9_plan: MissionPlan,
) -> None:
    """Handed over 6 s before T1, the remainder's first leg is 1.4 km: still no vertex turns by
    more than 0.7 L1 / R (L1 = 0.75 x 17 s x v / pi), T1's own turn from leg to leg included,
    nor anywhere after it, the joint at T2 included.

    Densified leg by leg, that leg was one segment, and T1 turned by 9.4 degrees (bound 8.1),
    flown by the mock at 0.67-0.79 of the minimum radius (bench_live). At T2, where the kept
    leg T2 -> W3 starts, the re-planned leg W2 -> T2 ended 50 m and 2 degrees off it until
    its join was made exact: 10.2 and 11.9 degrees at T2 and the vertex after it.
    """
    plan = fig9_plan.to_document()
    in_force = convert_plan(plan, OPTIONS)
    handover_s = snapped_handover_s(in_force.waypoints, 836.0)
    _, spliced = _popup_spliced_at(plan, in_force, handover_s)
    waypoints = [w for w in spliced.waypoints if handover_s - 1e-6 <= w.t_s]
    assert any(w.route_point == "T2" for w in waypoints)
    assert any(w.route_point == "T1" for w in waypoints[:5])
    radius_m = 1000.0 * plan.scenario.vehicle.min_turn_radius_km
    for i in range(1, len(waypoints) - 1):
        a, b, c = waypoints[i - 1], waypoints[i], waypoints[i + 1]
        dpsi = math.atan2(c.east_km - b.east_km, c.north_km - b.north_km) - math.atan2(
            b.east_km - a.east_km, b.north_km - a.north_km
        )
        turn_deg = math.degrees(abs(math.remainder(dpsi, 2 * math.pi)))
        speed_m_s = b.speed_m_s or 0.0
        bound_deg = math.degrees(0.7 * 0.75 * 17.0 * speed_m_s / math.pi / radius_m)
        assert turn_deg <= bound_deg + 0.3, (i, b.route_point, turn_deg, bound_deg)


def test_a_handover_is_put_off_to_a_waypoint_within_the_snap_never_earlier() -> None:
    def at(t_s: float) -> Waypoint:
        return Waypoint(0.0, t_s / 1000.0, t_s, 250.0, 30.0)

    waypoints = [at(0.0), at(100.0), at(104.0), at(200.0)]
    assert snapped_handover_s(waypoints, 95.0) == 100.0  # 5 s on: the waypoint's time
    assert snapped_handover_s(waypoints, 101.0) == 104.0
    assert snapped_handover_s(waypoints, 104.0) == 104.0  # on a waypoint already
    assert snapped_handover_s(waypoints, 150.0) == 150.0  # 50 s to the next: on the segment
    assert snapped_handover_s(waypoints, 100.0 - HANDOVER_SNAP_S - 0.1) == pytest.approx(89.9)
    assert snapped_handover_s(waypoints, 195.0) == 195.0  # never onto the last waypoint
