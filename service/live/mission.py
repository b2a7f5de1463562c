"""One vehicle flying a plan: followed by its telemetry, re-planned and spliced as threats change.

:class:`LiveMission` holds the plan and the mission in force, folds the vehicle's telemetry
into its state and its flown track (the state watcher hears every message on the link, so
nothing is lost while a mission is uploaded on it), and :meth:`LiveMission.apply` turns an
update into a new mission on the vehicle or leaves it the old one:

1. **predict**: the vehicle's plan time from its position (:mod:`service.live.progress`); the
   handover that far ahead that re-planning and uploading fit before it
   (:class:`HandoverLead`: the slowest of the last re-plans, or of a rehearsal at the start
   (:meth:`LiveMission.rehearse`), at the vehicle's measured pace, with a floor); the state
   there from the plan in force, moved onto the waypoint line the vehicle flies (where it is
   when its plan time reads the handover's);
2. **solve**: :func:`planner.replanning.replan` on the changed scenario;
3. **convert**: the remainder from the handover as items, spliced after the items in force
   (:mod:`service.mavlink.splice`);
4. **upload** and **verify** (read back, compared in the autopilot's own form);
5. **handover**: the current item set again where the autopilot needs it.

A re-plan that is not accepted, an upload or a verification that fails, or a handover that the
vehicle reaches first: the vehicle keeps (or is given back, verified) the mission in force, and
the record says why. One thread drives a live mission (:meth:`poll`, :meth:`apply`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

from planner.document import PlanDocument
from planner.evaluation import FlightMetrics, score_track
from planner.geodesy import geodetic_to_local
from planner.handover import (
    HandoverError,
    HandoverState,
    plan_offset_km,
    point_beside,
    predict_handover,
)
from planner.leg.compiled import compiling_in_background
from planner.leg.transcription import compile_ahead, popup_shapes
from planner.replanning import Replan, remainder_plan, replan
from planner.track import MAX_SAMPLE_SPACING_S, TrackSamples
from planner.updates import MissionUpdate, UpdateError, apply_update
from service.live.progress import line_position_km, plan_time_s
from service.mavlink.conversion import ConversionOptions, convert_plan, waypoint_seqs
from service.mavlink.link import MavlinkError, MavlinkLink
from service.mavlink.protocol import MissionClient, VerificationError, verify
from service.mavlink.splice import MissionInForce, SplicedMission, SpliceError, splice_mission
from service.mavlink.upload import restore_mission
from service.mavlink.vehicle_state import VehicleState, VehicleStateWatcher

Outcome = Literal["spliced", "kept", "rejected", "late", "failed"]

#: The rehearsal's radar (:meth:`LiveMission.rehearse`): this far to the left of the plan, and
#: this long after the handover: the issue's pop-up (12 km beside the track ahead), about the
#: middle of bench_live's cases (R4 beside the track 144-330 s after their handovers).
REHEARSAL_SIDE_KM = 12.0
REHEARSAL_AHEAD_S = 250.0


@dataclass
class HandoverLead:
    """How far ahead of the vehicle a handover is placed (mission seconds).

    The wall time of the slowest of the last ``window`` re-plans (prediction to verified, or to
    where a late one was given up; until one has been measured, the first guess
    ``first_guess_s`` or the mission's rehearsal, the longer), times ``margin``, at the pace
    the vehicle flies the plan (mission seconds per wall second), and never under ``floor_s``.
    """

    floor_s: float = 30.0
    first_guess_s: float = 3.0
    margin: float = 1.5
    window: int = 5
    measured_s: list[float] = field(default_factory=list)
    #: The rehearsal's wall time (:meth:`LiveMission.rehearse`), None until one ran.
    rehearsed_s: float | None = None

    def mission_s(self, pace: float) -> float:
        """Return the lead in mission seconds at ``pace`` mission seconds per wall second.

        Until a re-plan was measured the wall time is the first guess or the rehearsal,
        whichever is longer: a rehearsal is one sample, and a short lead loses the re-plan
        (measured on bench_live: a 1.7 s rehearsal, then a pop-up re-plan of 3.05 s that came
        late), where a long one costs only some exposure. On a machine slower than the guess
        the rehearsal makes the first lead long enough.
        """
        recent = self.measured_s[-self.window :]
        wall = max(recent) if recent else max(self.first_guess_s, self.rehearsed_s or 0.0)
        return max(self.floor_s, self.margin * wall * pace)


@dataclass
class ReplanRecord:
    """What became of one update: its outcome, why, and how long each step took (s)."""

    update_id: str
    outcome: Outcome
    reason: str
    plan_time_s: float | None = None
    handover_time_s: float | None = None
    replanned_legs: list[int] = field(default_factory=list)
    kept_legs: list[int] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)
    remainder_cost: float | None = None
    old_remainder_cost: float | None = None

    @property
    def total_s(self) -> float:
        """From the update to the last step (verified, or the step that ended it)."""
        return sum(self.timings_s.values())

    def to_json(self) -> dict[str, Any]:
        """JSON-able data."""
        return {**asdict(self), "total_s": self.total_s}

    def line(self) -> str:
        """One line for a terminal."""
        steps = " ".join(f"{k} {v:.2f}" for k, v in self.timings_s.items())
        head = f"update {self.update_id}: {self.outcome} ({self.reason})"
        return f"{head}; {steps}; total {self.total_s:.2f} s"


@dataclass(frozen=True)
class FlownPoint:
    """One telemetry position, in the plan's frame and on its clock."""

    wall_s: float
    plan_time_s: float
    north_km: float
    east_km: float
    velocity_north_km_s: float
    velocity_east_km_s: float
    current_seq: int
    #: The vehicle's own clock (GLOBAL_POSITION_INT's time since boot), None where not sent.
    vehicle_time_s: float | None = None


class _Laps:
    """The wall time of each step of a re-plan (s), each from the end of the one before."""

    def __init__(self) -> None:
        self.timings: dict[str, float] = {}
        self.clock = time.monotonic()

    def __call__(self, step: str) -> None:
        """Record ``step`` as ended now."""
        now = time.monotonic()
        self.timings[step] = now - self.clock
        self.clock = now


@dataclass
class _Prepared:
    """What the steps before the upload made of an update (``spliced`` None: they ended it).

    ``kept`` is the plan in force under the update's threats (None where the update was
    rejected before the solve): what the vehicle flies unless the new mission is spliced.
    """

    record: ReplanRecord
    kept: PlanDocument | None = None
    result: Replan | None = None
    handover: HandoverState | None = None
    spliced: SplicedMission | None = None


class LiveMission:
    """A vehicle flying ``plan`` as ``in_force`` (the items it holds), followed and re-planned.

    Parameters
    ----------
    link
        The link to the vehicle (its target set), used for telemetry and the mission protocol.
    plan, in_force
        The plan in force and the mission the vehicle holds for it.
    options
        How remainders become items (profile, tolerance, wind).
    lead
        How far ahead handovers are placed.
    on_record
        Called with each re-plan record as it is made (events for a ground station).
    """

    def __init__(
        self, link: MavlinkLink, plan: PlanDocument, in_force: MissionInForce,
        options: ConversionOptions, lead: HandoverLead | None = None,
        on_record: Callable[[ReplanRecord], None] | None = None, rate_hz: float = 4.0,
    ) -> None:  # fmt: skip
        self.link, self.plan, self.in_force, self.options = link, plan, in_force, options
        self.lead = lead if lead is not None else HandoverLead()
        self.on_record = on_record
        self.records: list[ReplanRecord] = []
        #: The rehearsal's record (:meth:`rehearse`), once it ran.
        self.rehearsal: ReplanRecord | None = None
        self._rehearsed = False
        self.flown: list[FlownPoint] = []
        self._seqs = waypoint_seqs(in_force.items, options.profile)
        self._ahead: threading.Thread | None = None
        self._compile_for_next_popup()
        self.watcher = VehicleStateWatcher(link, rate_hz=rate_hz, on_state=self._heard)

    @property
    def state(self) -> VehicleState:
        """The vehicle's last state."""
        return self.watcher.state

    def _heard(self, msg: Any, state: VehicleState) -> None:
        """Record each position, on the plan's clock (the watcher has folded it in)."""
        if msg.get_type() != "GLOBAL_POSITION_INT" or state.current_seq is None:
            return
        assert state.lat_deg is not None and state.lon_deg is not None  # a position was folded
        north, east, _ = geodetic_to_local(self.plan.scenario.origin, state.lat_deg, state.lon_deg)
        t = plan_time_s(
            self.in_force.waypoints, self._seqs, state.current_seq, float(north), float(east)
        )
        self.flown.append(
            FlownPoint(
                time.monotonic(), t, float(north), float(east),
                (state.velocity_north_m_s or 0.0) / 1000.0,
                (state.velocity_east_m_s or 0.0) / 1000.0, state.current_seq,
                state.time_boot_s,
            )
        )  # fmt: skip

    def poll(self, duration_s: float) -> VehicleState:
        """Listen for ``duration_s`` (telemetry is recorded as it comes)."""
        return self.watcher.poll(duration_s)

    @contextmanager
    def _listening(self) -> Iterator[None]:
        """Keep reading telemetry in a thread while the caller computes (not while it talks).

        Without it a re-plan's seconds of solving leave the telemetry queued in the socket, and
        the position the late check reads after the upload is as old as the solve: a vehicle
        already past the handover was once sent back to it (a 1.2 km loop, bench_live).
        """
        stop = threading.Event()

        def listen() -> None:
            while not stop.is_set():
                try:
                    self.watcher.poll(0.05)
                except MavlinkError:
                    return  # a silent vehicle: the upload after this finds out and says so

        thread = threading.Thread(target=listen, name="live-telemetry", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join(timeout=5.0)

    @property
    def plan_time_now_s(self) -> float | None:
        """The vehicle's plan time at its last position (None before one was heard)."""
        return self.flown[-1].plan_time_s if self.flown else None

    def pace(self) -> float:
        """Mission seconds flown per wall second, over the last 10 wall seconds (1 if unknown)."""
        recent = (
            [p for p in self.flown if p.wall_s >= self.flown[-1].wall_s - 10.0]
            if self.flown
            else []
        )
        if len(recent) < 2 or recent[-1].wall_s - recent[0].wall_s < 0.5:
            return 1.0
        rate = (recent[-1].plan_time_s - recent[0].plan_time_s) / (
            recent[-1].wall_s - recent[0].wall_s
        )
        return max(rate, 1e-3)

    def flown_track(self, since_s: float = -math.inf) -> TrackSamples:
        """Return the flown positions on the plan's clock, at most 1 s apart (for the evaluator)."""
        points = sorted((p for p in self.flown if p.plan_time_s >= since_s), key=lambda p: p.wall_s)
        if len(points) < 2:
            raise ValueError("flown: fewer than 2 positions heard")
        # The clock is set where the vehicle starts along the plan (the last position still at
        # the first one's plan time): a take-off and the climb out to the base before it come
        # out at negative times, not as a delay of the whole mission (ArduPlane SITL: 70 s).
        moved = next((i for i, p in enumerate(points) if p.plan_time_s > points[0].plan_time_s), 1)
        anchor = points[moved - 1]
        clock = [p.vehicle_time_s for p in points]
        if all(c is not None for c in clock) and bool(np.all(np.diff(np.array(clock)) >= 0)):
            # The vehicle's own clock spaces the samples: the mission's seconds as flown, at
            # any time scale, through a loiter, across a gap in the telemetry.
            assert anchor.vehicle_time_s is not None
            t = np.array(clock) - anchor.vehicle_time_s + anchor.plan_time_s
        else:  # no clock, or it was reset (a reboot): wall time at the measured pace
            wall = np.array([p.wall_s for p in points])
            t = (wall - anchor.wall_s) * self.pace() + anchor.plan_time_s
        grid = np.arange(t[0], t[-1], MAX_SAMPLE_SPACING_S / 2)
        values = [
            np.interp(grid, t, [getattr(p, k) for p in points])
            for k in ("north_km", "east_km", "velocity_north_km_s", "velocity_east_km_s")
        ]
        return TrackSamples(grid, *values)

    def flown_metrics(self, since_s: float = -math.inf) -> FlightMetrics:
        """Return the flown track scored on the tables, under the threats in force."""
        return score_track(self.flown_track(since_s), self.plan.scenario)

    def _compile_for_next_popup(self) -> None:
        """Compile what a pop-up radar's re-plan will solve in, while nothing waits on it.

        Every leg shape up to one radar more than the threats in force: at the start, and
        after each update (a radar added by one makes the next pop-up's count one higher).
        """
        self._ahead = compile_ahead(popup_shapes(self.plan.scenario))

    def _record(self, record: ReplanRecord) -> ReplanRecord:
        self._compile_for_next_popup()  # after the upload, not beside the solve
        self.records.append(record)
        if self.on_record is not None:
            self.on_record(record)
        return record

    def _prepare(
        self, update: MissionUpdate, update_id: str, now_s: float, lap: _Laps
    ) -> _Prepared:
        """Predict, solve and convert: what an update makes before anything is sent.

        Changes nothing of the mission; :meth:`apply` uploads what this makes, and
        :meth:`rehearse` only times it.
        """
        handover_s = now_s + self.lead.mission_s(self.pace())
        # The vehicle flies the waypoint line, not the plan's curve, and its plan time is read
        # off that line: when it reads the handover's time, the vehicle is on the line there.
        # The report's own offset from the curve does not persist to the handover (the chord's
        # sagitta where it was; measured 90 m to the left at 500 s on fig9, which, carried to
        # the handover 400 s on, started the re-plan beside the line and the vehicle swung
        # 120-280 m out to join it).
        on_line = line_position_km(self.in_force.waypoints, handover_s)
        try:
            offset = plan_offset_km(self.plan, handover_s, on_line)
            handover = predict_handover(self.plan, handover_s, offset)
            scenario = apply_update(self.plan.scenario, update, handover.first_leg_ahead)
        except (HandoverError, UpdateError) as exc:
            return _Prepared(
                ReplanRecord(update_id, "rejected", str(exc), now_s, timings_s=lap.timings)
            )
        lap("predict")
        # A shape met for the first time is compiled beside the solve, not before it: the first
        # four-radar re-plan of a flight waited 29 s for gcc and missed its handover.
        with self._listening(), compiling_in_background():
            result = replan(self.plan, scenario, update, handover)
        lap("solve")
        record = ReplanRecord(
            update_id, "kept", result.reason, now_s, handover.time_s, result.replanned,
            result.kept, lap.timings, result.remainder_cost, result.old_remainder_cost,
        )  # fmt: skip
        # Whatever becomes of the new mission, the threats in force are the new ones (the next
        # update and the flown score need them); the plan flown changes only with a splice.
        kept = (
            result.document
            if not result.replanned
            else self.plan.model_copy(update={"scenario": scenario})
        )
        if not result.accepted:
            return _Prepared(record, kept)
        try:
            with self._listening():
                plan = remainder_plan(result.document, handover.time_s)
                remainder = convert_plan(plan, self.options)
                spliced = splice_mission(self.in_force, remainder, handover.time_s)
        except (SpliceError, HandoverError, ValueError) as exc:
            record.outcome, record.reason = "failed", f"conversion: {exc}"
            return _Prepared(record, kept)
        lap("convert")
        return _Prepared(record, kept, result, handover, spliced)

    def rehearse_when_ready(self) -> ReplanRecord | None:
        """Run :meth:`rehearse` once, where no re-plan was measured yet, when it can be run.

        That is, once a position was heard and the pop-up shapes are compiled (a rehearsal
        beside gcc would time gcc's share of two cores). Called by whoever drives the mission,
        between polls; returns the rehearsal's record when it ran now.
        """
        if self._rehearsed or self.lead.measured_s or not self.flown:
            return None
        if self._ahead is not None and self._ahead.is_alive():
            return None
        self._rehearsed = True
        return self.rehearse()

    def rehearse(self) -> ReplanRecord | None:
        """Time a pop-up radar's re-plan on this machine and link before one is needed.

        The handover lead's first figure (:class:`HandoverLead`), measured rather than guessed:
        a radar :data:`REHEARSAL_SIDE_KM` to the left of the plan :data:`REHEARSAL_AHEAD_S`
        after the handover is predicted, solved and converted as :meth:`apply` would, and the
        mission in force is read back twice (for the upload, which has the same handshakes, and
        for the verification). Nothing is sent but the reads, and nothing changes but the
        lead: the rehearsal radar is not a threat. Returns the record (None where the plan
        ends too soon after the handover); its total is the lead's ``rehearsed_s`` where every
        step ran.
        """
        now_s = self.plan_time_now_s
        if now_s is None:
            return None
        lap = _Laps()
        beside_s = now_s + self.lead.mission_s(self.pace()) + REHEARSAL_AHEAD_S
        if beside_s >= float(self.plan.legs[-1].track().t_s[-1]):
            return None
        north, east = point_beside(self.plan, beside_s, -REHEARSAL_SIDE_KM)
        names = {r.name for r in self.plan.scenario.radars}
        name = next(f"rehearsal{k}" for k in range(len(names) + 1) if f"rehearsal{k}" not in names)
        update = MissionUpdate.model_validate(
            {"add_radars": [{"name": name, "north_km": north, "east_km": east}]}
        )
        prepared = self._prepare(update, "rehearsal", now_s, lap)
        record = prepared.record
        if prepared.spliced is not None:
            client = MissionClient(self.link)
            try:
                client.download()
                lap("upload")
                verify(client, self.in_force.items, self.options.profile)
                lap("verify")
            except (MavlinkError, VerificationError) as exc:
                record.reason = f"rehearsal read-back: {type(exc).__name__}: {exc}"
            else:
                self.lead.rehearsed_s = record.total_s
        record.reason = f"rehearsal, nothing uploaded: {record.reason}"
        self.rehearsal = record
        return record

    def apply(
        self, update: MissionUpdate, update_id: str, since_s: float | None = None
    ) -> ReplanRecord:
        """Re-plan for ``update`` and splice the result into the vehicle's mission, or keep it.

        ``since_s``: when the update arrived (``time.monotonic()``), if it waited in a queue:
        the wait is the record's first timing (``queued``).
        """
        lap = _Laps()
        if since_s is not None:
            lap.timings["queued"] = lap.clock - since_s
        now_s = self.plan_time_now_s
        if now_s is None:
            return self._record(ReplanRecord(update_id, "failed", "no position heard yet"))
        prepared = self._prepare(update, update_id, now_s, lap)
        record, kept = prepared.record, prepared.kept
        if prepared.spliced is None:  # rejected, kept or failed before the upload
            if kept is not None:
                self.plan = kept
            return self._record(record)
        assert kept is not None and prepared.result is not None and prepared.handover is not None
        result, handover, spliced = prepared.result, prepared.handover, prepared.spliced
        if (self.plan_time_now_s or now_s) >= handover.time_s:
            self.lead.measured_s.append(record.total_s)  # the lead was too short for it
            record.outcome, record.reason = (
                "late",
                "the vehicle reached the handover before the upload",
            )
            self.plan = kept
            return self._record(record)
        client = MissionClient(self.link)
        previous = list(self.in_force.items)
        try:
            client.upload(spliced.items)
            lap("upload")
            verify(client, spliced.items, self.options.profile)
            lap("verify")
        except (MavlinkError, VerificationError) as exc:
            restored = restore_mission(client, previous, self.options.profile)
            record.outcome, record.reason = "failed", f"{type(exc).__name__}: {exc}; {restored}"
            self.plan = kept
            return self._record(record)
        current = self.state.current_seq if self.state.current_seq is not None else -1
        late = spliced.missed(current) or (self.plan_time_now_s or now_s) >= handover.time_s
        if late:
            restored = restore_mission(client, previous, self.options.profile)
            self.lead.measured_s.append(record.total_s)  # the lead was too short for it
            record.outcome = "late"
            record.reason = f"the vehicle passed the handover (item {current}) first; {restored}"
            self.plan = kept
            return self._record(record)
        try:
            if spliced.needs_set_current(current):
                client.set_current(current)
        except MavlinkError as exc:
            restored = restore_mission(client, previous, self.options.profile)
            record.outcome, record.reason = "failed", f"set current: {exc}; {restored}"
            self.plan = kept
            return self._record(record)
        lap("handover")
        self.plan, self.in_force = result.document, spliced
        self._seqs = waypoint_seqs(spliced.items, self.options.profile)
        self.lead.measured_s.append(record.total_s)
        record.outcome = "spliced"
        record.reason = (
            f"{result.reason}; flying item {spliced.handover_seq} from {handover.time_s:.0f} s"
        )
        return self._record(record)
