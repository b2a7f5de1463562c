"""Re-planning the rest of a mission in flight, from the state the vehicle will be in.

The paper plans legs in receding-horizon order; here the horizon recedes while the aircraft
flies. Given the plan in force, the changed scenario (:func:`planner.updates.apply_update`) and
the predicted state at the handover (:func:`planner.handover.predict_handover`),
:func:`replan` re-solves only the legs the change can reach:

- a leg whose ends changed (a waypoint moved or removed, the final loiter moved);
- a leg whose flown track comes within :data:`~planner.leg.planning.OMITTED_RADAR_MARGIN_KM`
  of a new or moved radar's zone (outside it PD is 0, so the old track is still a local
  optimum of the new problem);
- a leg whose NLP modelled a removed radar or a moved radar where it was (the zone's absence
  may open a shorter way);
- the leg after a re-planned one that could not be joined to it.

The leg flown at the handover is re-planned from the predicted state, with its velocity imposed
(the boundary legs chain on). Each re-planned leg is warm-started from the plan in force: from
its own solve's primal-dual point where its NLP is unchanged (:mod:`planner.resumption`), else
from what is left of its track; and solved from the usual starts too where that fails or where
the old track runs into a new zone (its basin is the wrong one). A re-planned leg
followed by a kept one must end where the kept one starts, heading as it does
(:mod:`planner.joins`: loosely first, then warm to 2 m and 0.2 degrees),
so the kept legs fly as planned and the waypoints have no corner at the joint. The new
remainder is scored on the tables beside the old one under the new threats; it is accepted only
if every leg is flyable and it is no worse.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from planner.document import LegDocument, PlanDocument
from planner.ends import flown_route
from planner.evaluation import FlightMetrics, score_track
from planner.handover import HandoverState
from planner.joins import (
    EXACT_JOIN_HEADING_DEG,
    EXACT_JOIN_RADIUS_KM,
    joining,
    joins,
    moved_to,
    spliced_leg,
)
from planner.leg.judging import reference_cost
from planner.leg.planning import plan_leg, resolve_leg
from planner.leg.problem import LegBoundary
from planner.leg.results import LegResult
from planner.mission import leg_boundary, straight_route
from planner.reach import UpdateReach
from planner.resumption import resume
from planner.scenario import Scenario
from planner.track import TrackSamples
from planner.updates import MissionUpdate

#: The new remainder may cost this fraction more than the old one and still count as no worse
#: (the two are scored on the same tables; this is the evaluator's own resolution).
NO_WORSE_TOLERANCE = 1e-3


@dataclass(frozen=True)
class ReplanTimings:
    """Wall time of a re-plan's steps (s)."""

    solve_s: float
    scoring_s: float

    @property
    def total_s(self) -> float:
        """All of it."""
        return self.solve_s + self.scoring_s


@dataclass
class Replan:
    """The outcome of one re-plan.

    Attributes
    ----------
    document
        The whole mission with the new remainder: the plan in force up to the splice, then the
        new legs (the leg spliced into is one leg of the route, its two parts concatenated).
    handover
        The predicted state the remainder starts from.
    splice_time_s
        Mission time where the new part begins: the handover, or the start of the first leg the
        change reaches when that comes later.
    replanned, kept, from_scratch
        Route legs (indices into the changed scenario's flown route) re-solved, kept as they
        were, and among the re-solved those solved from the usual starts too (the warm start
        failed, or the old track ran into a new zone).
    remainder, old_remainder
        The new remainder's and the old plan's remainder's metrics from the splice, both under
        the new threats (``old_remainder`` is None when the route changed: the old plan no
        longer flies it).
    accepted, reason
        Whether the new remainder may replace the old one, and why (or why not).
    timings
        Wall time of the solves and of the scoring.
    remainder_cost, old_remainder_cost
        The objective on the tables of the two remainders (the acceptance compares these).
    """

    document: PlanDocument
    handover: HandoverState
    splice_time_s: float
    replanned: list[int]
    kept: list[int]
    from_scratch: list[int]
    remainder: FlightMetrics
    old_remainder: FlightMetrics | None
    accepted: bool
    reason: str
    timings: ReplanTimings
    remainder_cost: float
    old_remainder_cost: float | None


class _Remainder:
    """Re-plans the legs after a handover, one at a time (see :func:`replan`)."""

    def __init__(
        self, plan: PlanDocument, scenario: Scenario, update: MissionUpdate,
        handover: HandoverState,
    ) -> None:  # fmt: skip
        self.plan, self.scenario, self.handover = plan, scenario, handover
        # Solved under a deadline: limit repairs warm-started (SolverOptions.warm_repair).
        self.solving = scenario.model_copy(
            update={"solver": scenario.solver.model_copy(update={"warm_repair": True})}
        )
        self.route = flown_route(scenario)
        self.n_legs = len(self.route) - 1
        self.reach = UpdateReach.of(plan, scenario, update, handover.leg)
        self.replanned: list[int] = []
        self.kept: list[int] = []
        self.from_scratch: list[int] = []

    def _boundary(self, index: int, previous: TrackSamples | None) -> LegBoundary:
        """Leg ``index`` from the handover (``previous`` None) or from the previous leg's end."""
        usual = leg_boundary(self.scenario, index, None, self.route)
        if previous is None:
            start, velocity = self.handover.position_km, self.handover.velocity_km_s
        else:
            start = (float(previous.north_km[-1]), float(previous.east_km[-1]))
            velocity = (
                float(previous.velocity_north_km_s[-1]), float(previous.velocity_east_km_s[-1])
            )  # fmt: skip
        return LegBoundary(start, usual.end_km, usual.next_direction, velocity, None)

    def _solve(
        self, index: int, boundary: LegBoundary, t0_s: float, join: LegDocument | None
    ) -> LegDocument | None:
        """Plan one leg, warm-started from what is left of it in the plan in force.

        With ``join`` (the kept leg after it), the leg ends where that one starts, heading as it
        does (:mod:`planner.joins`), or None is returned where it could not. A leg solved from
        its previous flight alone is held to the exact join from the start: that flight joins
        exactly already (it is the plan in force's), so it stays in its basin. Where starts
        bowed around a new zone run, the join is loose first, then made exact from the chosen
        solve (exact from the start, one of seven fig9 pop-up re-plans lost its way round).
        """
        warm = None
        if index in self.reach.matched:
            after = self.handover.time_s if index == self.handover.leg else -math.inf
            warm = self.reach.old_tracks[self.reach.matched[index]].between(after)
            warm = warm if warm.t_s.size >= 3 else None
        # Re-solved in its own NLP, a leg the change hardly moves stays where it ended, on the
        # kept leg's start (R2 moved 0.42 km: W3 -> T3 in 0 iterations; held to the exact join
        # instead, the same solve took 109: its end rows' multipliers are the old bounds').
        resumed = self._resumed(index, self.solving, boundary, t0_s)
        if join is None:
            return self._document(resumed or self._plan(index, boundary, t0_s, warm))
        if resumed is not None and joins(
            resumed, join, EXACT_JOIN_RADIUS_KM, EXACT_JOIN_HEADING_DEG
        ):
            return self._document(resumed)
        exact_scenario, exact = joining(
            self.solving, boundary, join, EXACT_JOIN_RADIUS_KM, EXACT_JOIN_HEADING_DEG
        )
        if warm is not None and not self.reach.entered[index]:
            leg = self._plan(index, exact, t0_s, warm, exact_scenario, joined=True)
            if [a.start for a in leg.attempts] == ["previous"] and joins(
                leg, join, EXACT_JOIN_RADIUS_KM, EXACT_JOIN_HEADING_DEG
            ):
                return self._document(leg)
        scenario, loose = joining(self.solving, boundary, join)
        leg = self._plan(index, loose, t0_s, warm, scenario, joined=True)
        if not joins(leg, join) or leg.solution is None:
            return None
        tight = resolve_leg(
            exact_scenario, leg.index, leg.solution, leg.modelled_radars, exact, t0_s, "joined",
            leg.attempts, straight_is_option=False,
        )  # fmt: skip
        # Where the tight join does not converge within the limits, the loose one stands.
        if tight is not None and joins(tight, join, EXACT_JOIN_RADIUS_KM, EXACT_JOIN_HEADING_DEG):
            leg = tight
        return self._document(leg)

    def _document(self, leg: LegResult) -> LegDocument:
        return LegDocument.of(leg, self.scenario)

    def _resumed(
        self, index: int, scenario: Scenario, boundary: LegBoundary, t0_s: float
    ) -> LegResult | None:
        """Leg ``index`` re-solved warm from its solve in the plan in force, or None.

        Not for a leg the change runs into a new zone of (there its basin is the wrong one),
        nor for the leg flown at the handover (cut there: a new NLP); the rest is
        :func:`planner.resumption.resume`'s to check.
        """
        reach = self.reach
        if index not in reach.matched or index == self.handover.leg or reach.entered[index]:
            return None
        old = self.plan.legs[reach.matched[index]]
        return resume(scenario, index, old, boundary, t0_s, self.scenario.solver.final_radius_km)

    def _plan(
        self, index: int, boundary: LegBoundary, t0_s: float, warm: TrackSamples | None,
        scenario: Scenario | None = None, joined: bool = False,
    ) -> LegResult:  # fmt: skip
        """Plan one leg from its previous flight, with bows around new zones where it enters one.

        A ``joined`` leg (ending on the kept leg after it) is never judged to fly straight: that
        flight would not join, and the remainder as a whole is judged against the plan in force
        (R2 removed at 1400 s: T2 -> W3 judged straight joined nothing, and W3 -> T3, re-planned
        from the new arrival, cost 2.6k more than the plan in force's; the re-plan was rejected).
        """
        leg = plan_leg(
            scenario or self.solving, index, boundary, t0_s, previous=warm,
            previous_alone=not self.reach.entered[index], straighten=False,
            bows_around=self.reach.arrived_indices if self.reach.entered[index] else None,
            straight_is_option=not joined,
        )  # fmt: skip
        if (warm is None or any(a.start != "previous" for a in leg.attempts)) and (
            index not in self.from_scratch
        ):
            self.from_scratch.append(index)
        return leg

    def legs(self, first: int) -> list[LegDocument]:
        """Return the legs: the plan in force's until ``first``, then re-planned or kept."""
        plan, h = self.plan, self.handover.leg
        legs = [plan.legs[k] for k in range(h)]
        for j in range(h, first):
            legs.append(plan.legs[self.reach.matched[j]])
            self.kept.append(j)
        joined = True  # the leg before ends as it did in the plan in force
        for j in range(first, self.n_legs):
            if j > first and joined and not self.reach.affected[j]:
                kept = plan.legs[self.reach.matched[j]]
                legs.append(moved_to(kept, float(legs[-1].samples.t_s[-1])))
                self.kept.append(j)
                continue
            from_handover = j == h
            previous = None if from_handover else legs[-1].track()
            boundary = self._boundary(j, previous)
            t0 = self.handover.time_s if previous is None else float(previous.t_s[-1])
            nxt = j + 1
            join = (
                plan.legs[self.reach.matched[nxt]]
                if nxt < self.n_legs and not self.reach.affected[nxt]
                else None
            )
            leg = self._solve(j, boundary, t0, join)
            if leg is None:
                leg = self._solve(j, boundary, t0, None)  # its usual end, and the next leg too
                join = None
            assert leg is not None  # without a join there is always a leg
            joined = join is not None
            if from_handover:
                leg = spliced_leg(self.scenario, plan.legs[h], leg, self.handover.time_s)
            legs.append(leg)
            self.replanned.append(j)
        return legs


def replan(
    plan: PlanDocument, scenario: Scenario, update: MissionUpdate, handover: HandoverState
) -> Replan:
    """Re-plan what ``update`` reaches of ``plan``'s remainder after ``handover``.

    Parameters
    ----------
    plan
        The plan in force (its scenario the one before the update).
    scenario
        The changed scenario (``apply_update(plan.scenario, update, handover.first_leg_ahead)``).
    update
        The change (its names say which radars changed).
    handover
        The predicted state at the handover (:func:`planner.handover.predict_handover`).

    Returns
    -------
    Replan
        The spliced mission, what was re-planned and kept, both remainders' scores and whether
        the new one is accepted.
    """
    started = time.perf_counter()
    remainder = _Remainder(plan, scenario, update, handover)
    first = remainder.reach.first_reached
    h = handover.leg
    if first is None:
        legs = list(plan.legs)
        splice_s = handover.time_s
    else:
        legs = remainder.legs(first)
        splice_s = (
            handover.time_s
            if first == h
            else float(plan.legs[remainder.reach.matched[first]].samples.t_s[0])
        )
    solve_s = time.perf_counter() - started
    scoring = time.perf_counter()
    flight = TrackSamples.concatenate([leg.track() for leg in legs])
    new_track = flight.between(splice_s)
    new_metrics = score_track(new_track, scenario)
    new_cost = reference_cost(scenario, new_metrics, new_track)
    old_metrics: FlightMetrics | None = None
    old_cost: float | None = None
    same_route = remainder.n_legs == len(plan.legs)
    if same_route and all(j in remainder.reach.matched for j in range(h, remainder.n_legs)):
        old_track = plan.track().between(splice_s)
        old_metrics = score_track(old_track, scenario)
        old_cost = reference_cost(scenario, old_metrics, old_track)
    document = PlanDocument(
        scenario=scenario,
        succeeded=all(leg.status in ("succeeded", "straight_line") for leg in legs),
        legs=legs,
        metrics=score_track(flight, scenario),
        straight_line_metrics=score_track(straight_route(scenario), scenario),
        planning_time_s=time.perf_counter() - started,
    )
    scoring_s = time.perf_counter() - scoring
    flyable = [leg.index for leg in legs[h:] if leg.status not in ("succeeded", "straight_line")]
    if first is None:
        accepted, reason = False, "the update reaches no leg ahead: the plan in force stands"
    elif flyable:
        accepted, reason = False, f"legs {flyable} did not converge to a flyable track"
    elif old_cost is not None and new_cost > old_cost * (1 + NO_WORSE_TOLERANCE):
        accepted = False
        reason = (
            f"the new remainder costs {new_cost:.1f}, more than the plan in force under the new "
            f"threats ({old_cost:.1f})"
        )
    else:
        accepted = True
        reason = (
            f"the new remainder costs {new_cost:.1f} against {old_cost:.1f} for the plan in force"
            if old_cost is not None
            else f"the route changed; the new remainder costs {new_cost:.1f}"
        )
    return Replan(
        document, handover, splice_s, remainder.replanned, remainder.kept, remainder.from_scratch,
        new_metrics, old_metrics, accepted, reason, ReplanTimings(solve_s, scoring_s), new_cost,
        old_cost,
    )  # fmt: skip
