"""Where a leg's solves start from: which radars the NLP models, the bows, the events' cover.

The start strategy of :func:`planner.leg.planning.plan_leg`: the straight start (flown as the
aircraft can from its initial heading), bows to either side of each nearby radar, and with
temporal events a two-stage solve (without events first, then with them from that solution,
the low-PND periods placed over the track's breaches of the signature limit).
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from planner.arrays import FloatArray
from planner.evaluation import detection_profile
from planner.leg import guesses
from planner.leg.nlp import EVENT_EDGE_WIDTH_TAU
from planner.leg.problem import LegBoundary, LegProblem
from planner.leg.refinement import repair_limits, repairing_transcription
from planner.leg.solver import LegSolution
from planner.leg.transcription import LegTranscription, transcription_for
from planner.scenario import Radar, Scenario, Temporal
from planner.track import TrackSamples

#: Lateral clearance (km) beyond a zone's edge that the side-stepping initial guesses aim for.
GUESS_CLEARANCE_KM = 15.0
MAX_STARTS = 5


def distance_to_leg_km(boundary: LegBoundary, north_km: float, east_km: float) -> float:
    """Distance of a point from the leg's straight segment (km)."""
    (n0, e0), (nf, ef) = boundary.start_km, boundary.end_km
    length = boundary.length_km
    along = min(max(((north_km - n0) * (nf - n0) + (east_km - e0) * (ef - e0)) / length, 0), length)
    return math.hypot(
        n0 + along * (nf - n0) / length - north_km, e0 + along * (ef - e0) / length - east_km
    )


def relevant_radars(scenario: Scenario, boundary: LegBoundary) -> list[int]:
    """Return the indices of the radars a leg's NLP models (zones reaching into its corridor).

    The corridor bounds the track's distance from the leg's line, so a zone farther than that
    cannot be entered by a track that stays between the leg's ends;
    :func:`planner.leg.planning.plan_leg` checks the solved track against the others and
    re-solves with every radar if it came near one.
    """
    reach = scenario.solver.corridor_km
    return [
        k
        for k, radar in enumerate(scenario.radars)
        if distance_to_leg_km(boundary, radar.north_km, radar.east_km)
        <= radar.engagement_radius_km + reach
    ]


def lateral_offsets(
    scenario: Scenario, boundary: LegBoundary, radar_indices: list[int] | None = None
) -> list[float]:
    """Initial-guess bows: straight, then either side of every radar whose zone is near the leg.

    Bows are clipped to 95 % of the corridor so that every guess satisfies it.
    """
    n0, e0 = boundary.start_km
    length = boundary.length_km
    un, ue = boundary.direction
    limit = 0.95 * scenario.solver.corridor_km
    offsets = [0.0]
    indices = range(len(scenario.radars)) if radar_indices is None else radar_indices
    for radar in (scenario.radars[k] for k in indices):
        along = (radar.north_km - n0) * un + (radar.east_km - e0) * ue
        right = -(radar.north_km - n0) * ue + (radar.east_km - e0) * un  # right of travel > 0
        reach = radar.engagement_radius_km + GUESS_CLEARANCE_KM
        if -reach < along < length + reach and abs(right) < reach:
            # A half-sine bow of amplitude a passes the radar at about a * sin(pi * along / L).
            bulge = max(math.sin(math.pi * min(max(along / length, 0.1), 0.9)), 0.3)
            offsets += [
                min(max(o, -limit), limit)
                for o in ((right + reach) / bulge, (right - reach) / bulge)
            ]
    unique: list[float] = []
    for o in offsets:
        if all(abs(o - u) > 5.0 for u in unique):
            unique.append(o)
    return unique[:MAX_STARTS]


def low_pnd_cover(
    scenario: Scenario, radars: list[Radar], samples: TrackSamples, temporal_events: int
) -> FloatArray:
    """Return event durations whose low-PND periods cover a track's breaches of the limit.

    Durations are fractions of the leg; a breach is a signature over the high-PND limit inside a
    zone, by the tables, and the low periods cover them as far as they can.

    Periods alternate high, low, high, ...; the stretches of violation, merged until there are
    no more than low periods, each get one low period (at most ``low_pnd_max_fraction`` long,
    centred on the stretch if it is longer); periods left over get length 0.
    """
    temporal = scenario.temporal
    n = temporal_events
    profile = detection_profile(samples, radars, scenario.vehicle.altitude_km)
    radius = np.array([[r.engagement_radius_km] for r in radars])
    over = np.any(
        (profile.horizontal_range_km <= radius)
        & (profile.signature > temporal.high_pnd_signature_max),
        axis=0,
    )
    tau = (samples.t_s - samples.t_s[0]) / (samples.t_s[-1] - samples.t_s[0])
    edges = np.flatnonzero(np.diff(np.concatenate([[0], over.astype(int), [0]])))
    stretches = [
        [float(tau[a]), float(tau[b - 1])] for a, b in zip(edges[::2], edges[1::2], strict=True)
    ]
    while len(stretches) > n // 2:  # merge across the shortest gap
        gaps = [b[0] - a[1] for a, b in itertools.pairwise(stretches)]
        k = int(np.argmin(gaps))
        stretches[k : k + 2] = [[stretches[k][0], stretches[k + 1][1]]]
    if not stretches:
        equal: FloatArray = np.full(n, 1.0 / n)
        return equal
    margin = 2 * EVENT_EDGE_WIDTH_TAU  # the periods' edges are smooth steps this wide
    longest = temporal.low_pnd_max_fraction
    durations: list[float] = []
    at = 0.0
    for a, b in stretches:
        a, b = max(a - margin, at), min(b + margin, 1.0)
        if b - a > longest:
            middle = 0.5 * (a + b)
            a, b = max(middle - 0.5 * longest, at), middle + 0.5 * longest
        durations += [a - at, b - a]
        at = b
    durations.append(max(1.0 - at, 0.0))
    durations += [0.0] * (n - len(durations))
    out: FloatArray = np.asarray(durations[:n], dtype=float)
    out /= out.sum()
    return out


class StartStrategy:
    """Solves one leg from one start: a lateral bow, or the straight (flyable) flight.

    Parameters
    ----------
    scenario, problem
        The mission and the leg as the NLP sees it (its radars).
    transcription
        The leg's NLP.
    flyable
        The flight straight from the initial heading (the straight start when it is not the
        plain straight line).
    """

    def __init__(
        self,
        scenario: Scenario,
        problem: LegProblem,
        transcription: LegTranscription,
        flyable: TrackSamples | None,
    ) -> None:
        self.scenario, self.problem, self.transcription = scenario, problem, transcription
        self.flyable = flyable
        shape = transcription.shape
        # With temporal events, each start is first solved without them (the events' smooth
        # switches give IPOPT little to go on far from a low-observable path: from the plain
        # guesses fig9's legs into zones ended Infeasible_Problem_Detected), then with them
        # from that solution.
        self.relaxed: LegTranscription | None = (
            transcription_for(dataclasses.replace(shape, temporal_events=0))
            if shape.temporal_events
            else None
        )
        self.relaxed_problem = dataclasses.replace(problem, temporal=Temporal())

    @property
    def _first(self) -> LegTranscription:
        """The transcription a start is solved in first (without events when there are any)."""
        return self.relaxed if self.relaxed is not None else self.transcription

    def through(self, path: TrackSamples) -> FloatArray:
        """Return the unknowns of the first NLP closest to a sampled path (timed as sampled)."""
        elapsed = path.t_s - path.t_s[0]
        boundary = self.problem.boundary
        return guesses.initial_point(
            self._first.leg_nlp,
            boundary,
            north_km=path.north_km,
            east_km=path.east_km,
            tau=elapsed / elapsed[-1],
            theta=float(elapsed[-1]) * self.problem.vehicle.speed_max_km_s / boundary.length_km,
        )

    def initial_guess(self, offset_km: float) -> FloatArray:
        """Unknowns of the first NLP solved from this start."""
        if offset_km != 0.0 or self.flyable is None:
            return self._first.guess(self.problem.boundary, offset_km)
        # The straight start, flown as the aircraft can from its initial heading.
        return self.through(self.flyable)

    def repair(self, solution: LegSolution) -> LegSolution:
        """Re-solve a start's solution where its flown samples break a limit (or return it)."""
        return repair_limits(self.transcription, self.problem, solution)

    def _resolving(self, solution: LegSolution) -> LegTranscription:
        """Return the transcription ``solution`` was solved in (with slots where it has points)."""
        if solution.added_limit_tau:
            return repairing_transcription(
                self.transcription, self.problem.solver.added_limit_points
            )
        return self.transcription

    def fits(self, solution: LegSolution) -> bool:
        """Whether ``solution``'s primal-dual point has the size of this leg's NLP."""
        transcription = self._resolving(solution)
        return (solution.x.size, solution.lam_g.size, solution.lam_x.size) == (
            transcription.n_x, transcription.n_g, transcription.n_x,
        )  # fmt: skip

    def resolve(self, solution: LegSolution) -> LegSolution:
        """Solve again warm from ``solution``'s primal-dual point, its added limit points kept.

        A repaired solution has limit points in the slots of a shape of its own
        (:func:`planner.leg.refinement.repair_limits`), so it is solved in that shape.
        """
        problem = dataclasses.replace(self.problem, added_limit_tau=solution.added_limit_tau)
        transcription = self._resolving(solution)
        x = guesses.rescaled(transcription.leg_nlp, solution, problem.boundary)
        again = transcription.solve(problem, x, warm=dataclasses.replace(solution, x=x))
        return dataclasses.replace(
            again, limit_rounds=solution.limit_rounds, added_limit_tau=solution.added_limit_tau
        )

    def solve(self, offset_km: float) -> LegSolution:
        """Solve the leg from the start bowed by ``offset_km`` (0: the straight start)."""
        return self._solve_from(self.initial_guess(offset_km))

    def solve_path(self, path: TrackSamples) -> LegSolution:
        """Solve the leg from a sampled path (its spline fit, timed as sampled)."""
        return self._solve_from(self.through(path))

    def _solve_from(self, guess: FloatArray) -> LegSolution:
        if self.relaxed is None:
            return self.transcription.solve(self.problem, guess)
        path = self.relaxed.solve(self.relaxed_problem, guess)
        if path.success:
            samples = self.relaxed.trajectory(path, 0.0).sample()
            durations = low_pnd_cover(
                self.scenario,
                self.problem.radars,
                samples,
                self.transcription.shape.temporal_events,
            )
            start = guesses.with_events(self.transcription.leg_nlp, path.x, durations)
        else:
            start = guesses.with_events(self.transcription.leg_nlp, guess)
        solution = self.transcription.solve(self.problem, start)
        solution.solve_time_s += path.solve_time_s
        return solution
