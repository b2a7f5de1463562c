"""The plan document: the JSON a plan is written as, validated on the way back in.

``lowobs plan --json`` writes it, the service stores it as a job's result and reads it to make
missions; its schema is in the service's OpenAPI. Documents written before trajectories were
stored (no ``trajectory``, ``modelled_radars`` or ``planning_time_s``) still load: a leg without
its spline gets one through its samples.
"""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from pydantic import Field, model_validator

from planner.detour import DetourReport
from planner.evaluation import FlightMetrics
from planner.leg.results import Attempt, LegResult, LegStatus
from planner.scenario import Scenario, StrictModel
from planner.track import TrackSamples
from planner.trajectory import LegTrajectory

FloatList = list[float]


class SamplesDocument(StrictModel):
    """A leg's samples: times from the mission start, position, speed and heading."""

    t_s: FloatList
    north_km: FloatList
    east_km: FloatList
    speed_km_s: FloatList
    heading_rad: FloatList

    @model_validator(mode="after")
    def _one_length(self) -> SamplesDocument:
        lengths = {name: len(getattr(self, name)) for name in type(self).model_fields}
        if len(set(lengths.values())) != 1 or not lengths["t_s"]:
            raise ValueError(f"samples: got lengths {lengths}, expected one non-zero length")
        if np.any(np.diff(self.t_s) <= 0):
            raise ValueError("samples.t_s: got times that do not increase, expected ascending")
        return self

    @classmethod
    def of(cls, samples: TrackSamples) -> SamplesDocument:
        """Return the document of sampled flight."""
        return cls.model_validate(samples.to_json())

    def track(self) -> TrackSamples:
        """Return the samples as arrays (velocity from speed and heading)."""
        return TrackSamples.from_json(self.model_dump())


class TrajectoryDocument(StrictModel):
    """A :class:`planner.trajectory.LegTrajectory`: its B-splines in tau = (t - t0) / T."""

    knots: FloatList
    order: Annotated[int, Field(ge=1, le=20)]
    coefficients_north_km: FloatList
    coefficients_east_km: FloatList
    final_time_s: Annotated[float, Field(gt=0)]
    start_time_s: float

    @classmethod
    def of(cls, trajectory: LegTrajectory) -> TrajectoryDocument:
        """Return the document of a trajectory."""
        return cls(
            knots=trajectory.knots.tolist(),
            order=trajectory.order,
            coefficients_north_km=trajectory.coefficients[:, 0].tolist(),
            coefficients_east_km=trajectory.coefficients[:, 1].tolist(),
            final_time_s=trajectory.final_time_s,
            start_time_s=trajectory.start_time_s,
        )

    def trajectory(self) -> LegTrajectory:
        """Return the trajectory, ready to evaluate."""
        return LegTrajectory(
            np.asarray(self.knots),
            self.order,
            np.column_stack([self.coefficients_north_km, self.coefficients_east_km]),
            self.final_time_s,
            self.start_time_s,
        )


class SolveStateDocument(StrictModel):
    """Where a leg's chosen IPOPT solve ended: its primal-dual point, to warm-start a re-plan.

    In the units of the leg's NLP (positions over the leg's length, times over its time at top
    speed), so it fits only an NLP of the same shape, modelling the same radars, between ends
    near its own (:mod:`planner.resumption` checks all three and rescales to the new ends).
    """

    x: FloatList
    lam_g: FloatList
    lam_x: FloatList
    #: The limit points a repair added (tau), in the slots of the repairing shape.
    added_limit_tau: FloatList = Field(default_factory=list)
    limit_rounds: Annotated[int, Field(ge=0)] = 0
    #: The radars the NLP modelled, in their slots' order, by name.
    radar_names: list[str]
    #: The leg's ends as the NLP had them (the unknowns' scale: :class:`LegSolution`).
    start_km: tuple[float, float]
    end_km: tuple[float, float]


class LegDocument(StrictModel):
    """One planned leg: status, IPOPT's figures, reference scores, samples and trajectory."""

    index: Annotated[int, Field(ge=0)]
    status: LegStatus
    ipopt_status: str
    iterations: int
    solve_time_s: float
    final_time_s: float
    cost: float
    event_times_s: FloatList = Field(default_factory=list)
    reference_cost: float
    straight_line_reference_cost: float
    turn_then_straight_reference_cost: float
    attempts: list[Attempt] = Field(default_factory=list)
    samples: SamplesDocument
    metrics: FlightMetrics
    trajectory: TrajectoryDocument | None = None
    modelled_radars: list[int] = Field(default_factory=list)
    #: Zone-free pieces against the shortest zone-free paths (None in older documents).
    detour: DetourReport | None = None
    #: The chosen solve's primal-dual point where the leg flies it (``succeeded``), else None.
    solve_state: SolveStateDocument | None = None

    @classmethod
    def of(cls, leg: LegResult, scenario: Scenario) -> LegDocument:
        """Return the document of a leg planned in ``scenario``."""
        solution = leg.solution
        state = (
            SolveStateDocument(
                x=solution.x.tolist(),
                lam_g=solution.lam_g.tolist(),
                lam_x=solution.lam_x.tolist(),
                added_limit_tau=list(solution.added_limit_tau),
                limit_rounds=solution.limit_rounds,
                radar_names=[scenario.radars[k].name for k in leg.modelled_radars],
                start_km=solution.start_km,
                end_km=solution.end_km,
            )
            if solution is not None and solution.success and leg.status == "succeeded"
            else None
        )
        return cls(
            index=leg.index,
            status=leg.status,
            ipopt_status=leg.ipopt_status,
            iterations=leg.iterations,
            solve_time_s=leg.solve_time_s,
            final_time_s=leg.final_time_s,
            cost=leg.cost,
            event_times_s=leg.event_times_s,
            reference_cost=leg.reference_cost,
            straight_line_reference_cost=leg.straight_line_reference_cost,
            turn_then_straight_reference_cost=leg.turn_then_straight_reference_cost,
            attempts=leg.attempts,
            samples=SamplesDocument.of(leg.samples),
            metrics=leg.metrics,
            trajectory=TrajectoryDocument.of(leg.trajectory),
            modelled_radars=leg.modelled_radars,
            detour=leg.detour,
            solve_state=state,
        )

    def track(self) -> TrackSamples:
        """Return the leg's samples as arrays."""
        return self.samples.track()

    def leg_trajectory(self) -> LegTrajectory:
        """Return the leg as a function of time (through the samples for a document without one)."""
        if self.trajectory is not None:
            return self.trajectory.trajectory()
        return LegTrajectory.through_samples(self.track())


class PlanDocument(StrictModel):
    """A planned mission: scenario, legs, the flight's and the straight route's metrics."""

    scenario: Scenario
    succeeded: bool
    legs: Annotated[list[LegDocument], Field(min_length=1)]
    metrics: FlightMetrics
    straight_line_metrics: FlightMetrics
    planning_time_s: float | None = None

    @property
    def statuses(self) -> list[str]:
        """Each leg's status."""
        return [leg.status for leg in self.legs]

    def leg_tracks(self) -> list[TrackSamples]:
        """Each leg's samples as arrays."""
        return [leg.track() for leg in self.legs]

    def track(self) -> TrackSamples:
        """Return the whole flight's samples."""
        return TrackSamples.concatenate(self.leg_tracks())

    def to_json(self) -> dict[str, Any]:
        """JSON-able data."""
        return self.model_dump(mode="json")
