"""One vehicle flying a plan: followed by its telemetry, re-planned and spliced as threats change.

:class:`LiveMission` holds the plan and the mission in force, follows the vehicle
(:class:`service.live.following.VehicleFollower`: its state and its flown track) and
:meth:`LiveMission.apply` turns an update into a new mission on the vehicle or leaves it the
old one:

1. **predict**, **solve**, **convert** (:func:`service.live.preparation.prepare`), from the
   vehicle's plan time and a handover that far ahead that re-planning and uploading fit
   before it (:class:`service.live.records.HandoverLead`: the slowest of the last re-plans, or
   of a rehearsal at the start (:meth:`LiveMission.rehearse`), at the vehicle's measured pace,
   with a floor);
2. **upload** and **verify** (read back, compared in the autopilot's own form);
3. **handover**: the current item set again where the autopilot needs it.

A re-plan that is not accepted, an upload or a verification that fails, or a handover that the
vehicle reaches first: the vehicle keeps (or is given back, verified) the mission in force, and
the record says why; a late one is then made once more with the lead it measured. One thread
drives a live mission (:meth:`poll`, :meth:`apply`).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

from planner.document import PlanDocument
from planner.evaluation import FlightMetrics, score_track
from planner.leg.solver_processes import workers_ready
from planner.leg.transcription import compile_ahead, popup_shapes
from planner.track import TrackSamples
from planner.updates import MissionUpdate
from service.live.flown_track import FlownPoint
from service.live.following import VehicleFollower
from service.live.preparation import Prepared, prepare
from service.live.progress import snapped_handover_s
from service.live.records import HandoverLead, Laps, ReplanRecord
from service.live.rehearsal import rehearsal_update
from service.mavlink.conversion import ConversionOptions, waypoint_seqs
from service.mavlink.link import MavlinkError, MavlinkLink
from service.mavlink.protocol import MissionClient, VerificationError, verify
from service.mavlink.splice import MissionInForce
from service.mavlink.upload import restore_mission
from service.mavlink.vehicle_state import VehicleState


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
    rate_hz
        The telemetry rate asked of the vehicle.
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
        self._ahead: threading.Thread | None = None
        self._compile_for_next_popup()
        self.follower = VehicleFollower(
            link, plan.scenario.origin, in_force.waypoints,
            waypoint_seqs(in_force.items, options.profile), rate_hz,
        )  # fmt: skip

    @property
    def state(self) -> VehicleState:
        """The vehicle's last state."""
        return self.follower.state

    @property
    def flown(self) -> list[FlownPoint]:
        """Every position heard, on the plan's clock (a restart puts the stored ones back)."""
        return self.follower.track.flown

    @flown.setter
    def flown(self, points: list[FlownPoint]) -> None:
        self.follower.track.flown = points

    def poll(self, duration_s: float) -> VehicleState:
        """Listen for ``duration_s`` (telemetry is recorded as it comes)."""
        return self.follower.poll(duration_s)

    @property
    def plan_time_now_s(self) -> float | None:
        """The vehicle's plan time at its last position (None before one was heard)."""
        return self.follower.track.plan_time_now_s

    def flown_track(self, since_s: float = -math.inf) -> TrackSamples:
        """Return the flown positions on the plan's clock, at most 1 s apart (for the evaluator)."""
        return self.follower.track.flown_track(since_s)

    def flown_metrics(self, since_s: float = -math.inf) -> FlightMetrics:
        """Return the flown track scored on the tables, under the threats in force."""
        return score_track(self.flown_track(since_s), self.plan.scenario)

    def _compile_for_next_popup(self) -> None:
        """Compile what a pop-up radar's re-plan will solve in, while nothing waits on it.

        Every leg shape up to one radar more than the threats in force: at the start, and
        after each update (a radar added by one makes the next pop-up's count one higher).
        """
        self._ahead = compile_ahead(popup_shapes(self.plan.scenario))

    def _record(self, record: ReplanRecord, compile_ahead: bool = True) -> ReplanRecord:
        if compile_ahead:
            self._compile_for_next_popup()  # after the upload, not beside the solve
        self.records.append(record)
        if self.on_record is not None:
            self.on_record(record)
        return record

    def _prepare(
        self, update: MissionUpdate, update_id: str, now_s: float, handover_s: float, lap: Laps
    ) -> Prepared:
        """:func:`service.live.preparation.prepare` on the plan and the mission in force."""
        return prepare(
            self.plan, self.in_force, self.options, update, update_id, now_s, handover_s, lap,
            self.follower.listening,
        )  # fmt: skip

    def _handover_s(self, now_s: float) -> float:
        """Return the plan time of a handover placed now: the lead ahead of ``now_s``.

        Put off to the next waypoint of the mission in force where that is close
        (:func:`service.live.progress.snapped_handover_s`).
        """
        lead_s = self.lead.mission_s(self.follower.track.pace())
        return snapped_handover_s(self.in_force.waypoints, now_s + lead_s)

    def rehearse_when_ready(self) -> ReplanRecord | None:
        """Run :meth:`rehearse` once, where no re-plan was measured yet, when it can be run.

        That is, once a position was heard, the pop-up shapes are compiled and the solver
        workers have started (a rehearsal beside gcc would time gcc's share of two cores, one
        beside a starting fork server its imports). Called by whoever drives the mission,
        between polls; returns the rehearsal's record when it ran now.
        """
        if self._rehearsed or self.lead.measured_s or not self.flown:
            return None
        if (self._ahead is not None and self._ahead.is_alive()) or not workers_ready():
            return None
        self._rehearsed = True
        return self.rehearse()

    def rehearse(self) -> ReplanRecord | None:
        """Time a pop-up radar's re-plan on this machine and link before one is needed.

        The handover lead's first figure (:class:`HandoverLead`), measured rather than guessed:
        the rehearsal's radar (:func:`service.live.rehearsal.rehearsal_update`) is predicted,
        solved and converted as :meth:`apply` would, and the mission in force is read back
        twice (for the upload, which has the same handshakes, and for the verification).
        Nothing is sent but the reads, and nothing changes but the lead: the rehearsal radar is
        not a threat. Returns the record (None where the plan ends too soon after the
        handover); its total is the lead's ``rehearsed_s`` where every step ran.
        """
        now_s = self.plan_time_now_s
        if now_s is None:
            return None
        lap = Laps()
        handover_s = self._handover_s(now_s)
        update = rehearsal_update(self.plan, handover_s)
        if update is None:
            return None
        prepared = self._prepare(update, "rehearsal", now_s, handover_s, lap)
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

        A re-plan that comes late (the vehicle reached its handover first) is made once more,
        from the plan it was made for, with the lead it has just measured: the update still
        holds and the vehicle has not been given it. The late record is published as it is; the
        one returned is the second try's, whose first timing (``late try``) is the first's
        total, so its total runs from the update to the second try's end.
        """
        before = self.plan
        lap = Laps()
        if since_s is not None:
            lap.timings["queued"] = lap.clock - since_s
        record = self._apply_once(update, update_id, lap, again=True)
        if record.outcome != "late":
            return self._record(record)
        self._record(record, compile_ahead=False)  # no gcc beside the second try's solve
        self.plan = before
        lap = Laps()
        lap.timings["late try"] = record.total_s
        return self._record(self._apply_once(update, update_id, lap, again=False))

    def _apply_once(
        self, update: MissionUpdate, update_id: str, lap: Laps, again: bool
    ) -> ReplanRecord:
        """One try of :meth:`apply` (``again``: a late one will be tried once more)."""
        then = "; made again with the lead it measured" if again else ""
        now_s = self.plan_time_now_s
        if now_s is None:
            return ReplanRecord(update_id, "failed", "no position heard yet")
        prepared = self._prepare(update, update_id, now_s, self._handover_s(now_s), lap)
        record, kept = prepared.record, prepared.kept
        if prepared.spliced is None:  # rejected, kept or failed before the upload
            if kept is not None:
                self.plan = kept
            return record
        assert kept is not None and prepared.result is not None and prepared.handover is not None
        result, handover, spliced = prepared.result, prepared.handover, prepared.spliced
        if (self.plan_time_now_s or now_s) >= handover.time_s:
            self.lead.measured_s.append(record.own_s)  # the lead was too short for it
            record.outcome, record.reason = (
                "late",
                f"the vehicle reached the handover before the upload{then}",
            )
            self.plan = kept
            return record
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
            return record
        current = self.state.current_seq if self.state.current_seq is not None else -1
        late = spliced.missed(current) or (self.plan_time_now_s or now_s) >= handover.time_s
        if late:
            restored = restore_mission(client, previous, self.options.profile)
            self.lead.measured_s.append(record.own_s)  # the lead was too short for it
            record.outcome = "late"
            record.reason = (
                f"the vehicle passed the handover (item {current}) first; {restored}{then}"
            )
            self.plan = kept
            return record
        try:
            if spliced.needs_set_current(current):
                client.set_current(current)
        except MavlinkError as exc:
            restored = restore_mission(client, previous, self.options.profile)
            record.outcome, record.reason = "failed", f"set current: {exc}; {restored}"
            self.plan = kept
            return record
        lap("handover")
        self.plan, self.in_force = result.document, spliced
        self.follower.follow(spliced.waypoints, waypoint_seqs(spliced.items, self.options.profile))
        self.lead.measured_s.append(record.own_s)
        record.outcome = "spliced"
        record.reason = (
            f"{result.reason}; flying item {spliced.handover_seq} from {handover.time_s:.0f} s"
        )
        return record
