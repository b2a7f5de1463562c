"""What a mission update reaches of the plan in force's remainder, leg by leg.

Before a re-plan solves anything (:mod:`planner.replanning`) it reads the change against the
plan in force: which old leg each leg of the changed route is (the same start, end and exit),
which legs the change reaches (see :mod:`planner.replanning`'s list), and which of those run
into a new zone, where the old track's basin is the wrong one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planner.document import PlanDocument
from planner.ends import flown_route
from planner.leg.planning import OMITTED_RADAR_MARGIN_KM
from planner.leg.problem import LegBoundary
from planner.leg.starts import distance_to_leg_km
from planner.mission import leg_boundary
from planner.scenario import Radar, RoutePoint, Scenario
from planner.track import TrackSamples
from planner.updates import MissionUpdate

#: A track enters a new zone only where it comes this much closer to the radar than its ends
#: (:func:`_enters`).
DIP_KM = 1.0


@dataclass(frozen=True)
class UpdateReach:
    """Which legs after a handover a change reaches (indices into the changed flown route).

    Attributes
    ----------
    matched
        The old leg of each new one with the same problem (start, end, exit), from the
        handover's leg on.
    old_tracks
        The plan in force's track of each matched old leg.
    affected
        Per leg from the handover's on: whether the change reaches it (unmatched legs are).
    entered
        Per leg from the handover's on: whether its old track runs into a new zone (not
        counting a moved radar's zone it was in already).
    arrived_indices
        The changed scenario's radars that are new or moved (the re-plan bows around these).
    """

    matched: dict[int, int]
    old_tracks: dict[int, TrackSamples]
    affected: dict[int, bool]
    entered: dict[int, bool]
    arrived_indices: list[int]

    @classmethod
    def of(
        cls, plan: PlanDocument, scenario: Scenario, update: MissionUpdate, first_leg: int
    ) -> UpdateReach:
        """Read ``update`` (``scenario`` after it) against ``plan`` from leg ``first_leg`` on."""
        old_route, new_route = flown_route(plan.scenario), flown_route(scenario)
        n_legs = len(new_route) - 1
        matched = _match_old_legs(plan.scenario, old_route, scenario, new_route, first_leg)
        names = update.changed_radar_names
        arrived = [r for r in scenario.radars if r.name in names]
        gone = [r for r in plan.scenario.radars if r.name in names]
        old_tracks = {k: plan.legs[k].track() for k in matched.values()}
        affected = {
            j: j not in matched
            or _reached(
                scenario, leg_boundary(plan.scenario, matched[j], None, old_route),
                old_tracks[matched[j]], arrived, gone,
            )
            for j in range(first_leg, n_legs)
        }  # fmt: skip
        # A leg whose flown track runs into a new zone: the old track's basin is the wrong
        # one (the warm start alone kept fig9's track through a pop-up zone: 18 % less
        # exposure, where the usual starts beside it found 90 %).
        # A moved radar counts only where the track enters its new zone and not its old one
        # (moved 0.4 km, R2 made three fig9 legs run all their starts for the same basin).
        entered = {
            j: j in matched
            and any(
                _enters(old_tracks[matched[j]], [r])
                and not _enters(old_tracks[matched[j]], [g for g in gone if g.name == r.name])
                for r in arrived
            )
            for j in range(first_leg, n_legs)
        }
        # Their extra starts bow around the new zones only, and the warm start stands in for the
        # straight one (fig9's pop-up: 3 starts, not 6).
        arrived_indices = [k for k, r in enumerate(scenario.radars) if r.name in names]
        return cls(matched, old_tracks, affected, entered, arrived_indices)

    @property
    def first_reached(self) -> int | None:
        """The first leg the change reaches (from the handover's), or None."""
        return next((j for j, hit in self.affected.items() if hit), None)


LegKey = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]


def _key(scenario: Scenario, route: Sequence[RoutePoint], index: int) -> LegKey:
    """Return what fixes a leg's problem apart from its start state: start, end and exit."""
    boundary = leg_boundary(scenario, index, None, route)
    return (route[index].north_km, route[index].east_km), boundary.end_km, boundary.next_direction


def _match_old_legs(
    old: Scenario, old_route: Sequence[RoutePoint], new: Scenario, new_route: Sequence[RoutePoint],
    first: int,
) -> dict[int, int]:  # fmt: skip
    """Map new leg indices to old ones with the same problem, for legs from ``first`` on."""
    old_keys = {k: _key(old, old_route, k) for k in range(first, len(old_route) - 1)}
    matched: dict[int, int] = {}
    k = first
    for j in range(first, len(new_route) - 1):
        key = _key(new, new_route, j)
        for candidate in range(k, len(old_route) - 1):
            if all(math.dist(p, q) < 1e-9 for p, q in zip(old_keys[candidate], key, strict=True)):
                matched[j], k = candidate, candidate + 1
                break
    return matched


def _reached(
    scenario: Scenario, boundary: LegBoundary, track: TrackSamples, arrived: list[Radar],
    gone: list[Radar],
) -> bool:  # fmt: skip
    """Whether a radar change reaches a leg (see the module's list)."""
    for radar in arrived:
        distance = np.hypot(track.north_km - radar.north_km, track.east_km - radar.east_km)
        if float(distance.min()) < radar.engagement_radius_km + OMITTED_RADAR_MARGIN_KM:
            return True
    reach = scenario.solver.corridor_km
    return any(
        distance_to_leg_km(boundary, radar.north_km, radar.east_km)
        <= radar.engagement_radius_km + reach
        for radar in gone
    )


def _enters(track: TrackSamples, arrived: list[Radar]) -> bool:
    """Whether ``track`` enters the zone of a radar that arrived deeper than its ends must.

    A track that starts or ends inside a zone is in it near that end from any start, so it
    counts only where it comes closer to the radar than :data:`DIP_KM` inside its nearer end
    (fig9's pop-up beside T1 -> W2 at 1200 s puts W2 38 km from the radar, inside its 40 km
    zone: leg W2 -> T2, closest at W2 itself, ran all its starts for that, and its warm start
    was within 0.3 % of the best of them in the three such re-plans measured; leg T1 -> W2,
    12 km from the radar, does need them).
    """
    for r in arrived:
        distance_km = np.hypot(track.north_km - r.north_km, track.east_km - r.east_km)
        closest_km = float(distance_km.min())
        ends_km = min(float(distance_km[0]), float(distance_km[-1]))
        if closest_km < r.engagement_radius_km and closest_km < ends_km - DIP_KM:
            return True
    return False
