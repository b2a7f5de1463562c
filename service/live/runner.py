"""One live mission followed in its own thread, everything it learns recorded in the store.

A :class:`MissionRunner` uploads, verifies and starts the plan (a new mission) or reads the
vehicle's mission back and compares it with the one in force (a mission the service was
following when it stopped), then follows the vehicle with a
:class:`service.live.mission.LiveMission` and applies the updates queued for it, one at a time,
in the order received.

What is recorded survives a restart: the mission (plan in force, items in force, last state),
each update with its re-plan's record, and the flown track (:class:`service.live.flown.FlownLog`,
written in batches every :data:`FLUSH_S`). A vehicle that falls silent is reconnected to, and
its mission read back before anything is sent to it; one that holds a mission other than the
one in force is left alone (``diverged``).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from planner.document import PlanDocument
from planner.handover import first_leg_ahead
from planner.updates import MissionUpdate, apply_update
from service.live.events import EventLog
from service.live.flown import FlownLog
from service.live.mission import LiveMission
from service.live.records import HandoverLead, ReplanRecord
from service.mavlink.conversion import ConversionError, ConversionOptions, Waypoint
from service.mavlink.items import MissionItem, Profile
from service.mavlink.link import MavlinkError, MavlinkLink
from service.mavlink.protocol import MissionClient, compare_missions
from service.mavlink.upload import ThrottledProgress, UploadRequest, UploadStage, upload_plan
from service.store import ACTIVE_LIVE_STATUSES, LiveMissionRecord, LiveStatus, Store

log = logging.getLogger("lowobs.live")

#: The flown track and the state go to the store this often (s): at most this much telemetry is
#: lost with the process.
FLUSH_S = 2.0
#: A state event this often (s) while the vehicle is heard.
STATE_EVENT_S = 0.5
#: The flown exposure in the state is re-scored this often (s; the tables on the whole track).
SCORE_S = 5.0
#: Between attempts to reach a silent vehicle (s).
RECONNECT_WAIT_S = 1.0


@dataclass(frozen=True)
class LiveRequest:
    """How a live mission talks to its vehicle (stored with it, the key excepted)."""

    connection: str
    profile: Profile = "ardupilot"
    tolerance_m: float = 100.0
    lead_floor_s: float = 30.0
    heartbeat_timeout_s: float = 10.0
    key: bytes | None = field(default=None, repr=False)

    def to_json(self) -> dict[str, Any]:
        """Return the request as stored (never the signing key)."""
        return {
            "connection": self.connection, "profile": self.profile,
            "tolerance_m": self.tolerance_m, "lead_floor_s": self.lead_floor_s,
            "heartbeat_timeout_s": self.heartbeat_timeout_s,
        }  # fmt: skip


@dataclass(frozen=True)
class StoredMission:
    """The mission in force as stored: its items and the waypoints behind them."""

    items: list[MissionItem]
    waypoints: list[Waypoint]

    def to_json(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "items": [asdict(it) for it in self.items],
            "waypoints": [asdict(w) for w in self.waypoints],
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> StoredMission:
        """Read the stored form back."""
        return cls(
            [MissionItem(**it) for it in data["items"]],
            [Waypoint(**w) for w in data["waypoints"]],
        )


class MissionRunner:
    """Follows one vehicle for one live mission, in its own thread (see the module's doc)."""

    def __init__(
        self, store: Store, record: LiveMissionRecord, request: LiveRequest, events: EventLog,
        on_end: Callable[[str], None],
    ) -> None:  # fmt: skip
        self.store, self.id, self.request, self.events = store, record.id, request, events
        self.plan = PlanDocument.model_validate(record.plan)
        self.in_force = (
            StoredMission.from_json(record.in_force) if record.in_force is not None else None
        )
        self.status: LiveStatus = record.status
        self.updates: queue.Queue[tuple[str, MissionUpdate, float]] = queue.Queue()
        self.live: LiveMission | None = None
        self.reconnects = 0
        self._stop = threading.Event()
        self._detached = False
        self.flown_log = FlownLog(store, record.id, record.state)
        self._on_end = on_end
        self._state: dict[str, Any] = dict(record.state)
        #: The flown track's last score, and when each periodic step last ran (:meth:`_due`).
        self._metrics: dict[str, Any] | None = self._state.get("flown")
        self._last_s: dict[str, float] = {}
        self._thread = threading.Thread(target=self._run, name=f"live-{self.id[:8]}", daemon=True)

    @property
    def state(self) -> dict[str, Any]:
        """The last state summary (position, item, mission time, flown score, link health)."""
        return self._state

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        """Start following the vehicle."""
        self._thread.start()

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop following (the vehicle keeps flying the mission it holds): ``stopped``."""
        self._stop.set()
        self._thread.join(timeout_s)

    def detach(self, timeout_s: float = 10.0) -> None:
        """Stop following but leave the status as it is: the next process takes it up again."""
        self._detached = True
        self.stop(timeout_s)

    def _set_status(self, status: LiveStatus, error: str | None = None, **fields: Any) -> None:
        self.status = status
        final = status not in ACTIVE_LIVE_STATUSES
        self.store.update_live_mission(
            self.id, status=status, error=error,
            finished_at=time.time() if final else None, **fields,
        )  # fmt: skip
        self.events.publish("status", {"status": status, "error": error})
        log.info("live mission %s: %s", status, error or "", extra={"mission_id": self.id})

    def _run(self) -> None:
        try:
            self._follow()
        except Exception as exc:  # the record says why; the thread must not die silently
            log.exception("live mission failed", extra={"mission_id": self.id})
            self._flush()
            self._set_status("failed", f"{type(exc).__name__}: {exc}")
        finally:
            self.events.closed = True
            self._on_end(self.id)

    # -- the loop ----------------------------------------------------------------------------
    def _upload_and_start(self) -> bool:
        request = UploadRequest(
            self.request.connection, self.request.profile, self.request.tolerance_m,
            verify=True, start=True, key=self.request.key,
            heartbeat_timeout_s=self.request.heartbeat_timeout_s,
        )  # fmt: skip

        def progress(stage: UploadStage, done: int, total: int) -> None:
            self.events.publish("upload_progress", {"stage": stage, "done": done, "total": total})

        try:
            outcome = upload_plan(self.plan, request, ThrottledProgress(progress))
        except (MavlinkError, ConversionError, OSError, ValueError) as exc:
            self._set_status("failed", f"upload: {type(exc).__name__}: {exc}")
            return False
        self.in_force = StoredMission(outcome.conversion.items, outcome.conversion.waypoints)
        self.store.update_live_mission(self.id, in_force=self.in_force.to_json())
        self.events.publish("warning" if outcome.resends else "upload", outcome.to_json())
        return True

    def _connect(self) -> MavlinkLink | None:
        """Open the link and read the vehicle's mission back; None when stopped first.

        Nothing is sent to a vehicle whose mission is not the one in force (``diverged``).
        """
        assert self.in_force is not None
        while not self._stop.is_set():
            link = MavlinkLink(self.request.connection, key=self.request.key)
            try:
                link.wait_heartbeat(self.request.heartbeat_timeout_s)
                held = MissionClient(link).download()
            except MavlinkError as exc:
                link.close()
                self.events.publish("warning", {"message": f"vehicle not reached: {exc}"})
                self._stop.wait(RECONNECT_WAIT_S)
                continue
            except BaseException:
                link.close()
                raise
            problems = compare_missions(self.in_force.items, held, self.request.profile)
            if problems:
                link.close()
                self._set_status(
                    "diverged",
                    f"the vehicle holds another mission than the one in force "
                    f"({len(held)} items; {'; '.join(problems[:3])}): not managed any more",
                )
                return None
            return link
        return None

    def _follow(self) -> None:
        if self.in_force is None and not self._upload_and_start():
            return
        assert self.in_force is not None
        restored = self.flown_log.restore()
        updates = self.store.live_updates_of(self.id)
        records = [
            ReplanRecord(**{k: v for k, v in u.record.items() if k != "total_s"})
            for u in updates
            if u.record is not None
        ]
        for update in updates:
            if update.status == "queued":  # posted before a restart, not yet applied
                self.updates.put((update.id, MissionUpdate.model_validate(update.body), 0.0))
        options = ConversionOptions(self.request.profile, self.request.tolerance_m)
        while not self._stop.is_set():
            if self.status != "starting":
                self._set_status("reconnecting")
            link = self._connect() if self.status != "starting" else self._open()
            if link is None:
                return
            with link:
                live = LiveMission(
                    link, self.plan, self.in_force, options,
                    HandoverLead(floor_s=self.request.lead_floor_s), self._replanned,
                )  # fmt: skip
                live.flown, live.records = restored, records
                self.flown_log.resume(restored)
                live.lead.measured_s = [
                    r.own_s for r in records if r.outcome in ("spliced", "late")
                ]
                self.live = live
                self._set_status("flying")
                ended = self._watch(live)
                restored, records = live.flown, live.records
            if ended:
                return
            self.reconnects += 1

    def _open(self) -> MavlinkLink:
        link = MavlinkLink(self.request.connection, key=self.request.key)
        try:
            link.wait_heartbeat(self.request.heartbeat_timeout_s)
        except BaseException:
            link.close()
            raise
        return link

    def _watch(self, live: LiveMission) -> bool:
        """Follow until stopped or complete (True), or until the vehicle falls silent (False)."""
        self._last_s = dict.fromkeys(("score", "state", "flush"), 0.0)
        while not self._stop.is_set():
            try:
                state = live.poll(0.1)
                self._apply_next(live)
                rehearsal = live.rehearse_when_ready()
                if rehearsal is not None:  # what the first handover lead is measured from
                    self.events.publish("rehearsal", rehearsal.to_json())
            except MavlinkError as exc:
                self.events.publish("warning", {"message": f"vehicle silent: {exc}"})
                self._flush()
                return False
            self._report(live)
            if state.current_seq == len(live.in_force.items) - 1 and not self.updates.qsize():
                self._flush()
                self._set_status("complete", state=self._state_json(live, self._score(live)))
                return True
        self._flush()
        if self.status in ACTIVE_LIVE_STATUSES and not self._detached:
            self._set_status("stopped", "stopped by the operator; the vehicle flies on")
        return True

    def _due(self, what: str, every_s: float) -> bool:
        """Return whether ``what`` (score, state, flush) is due, and if so restart its period."""
        now = time.monotonic()
        if now - self._last_s[what] < every_s:
            return False
        self._last_s[what] = now
        return True

    def _report(self, live: LiveMission) -> None:
        """Re-score the flown track, publish the state and write to the store, each when due."""
        if len(live.flown) >= 2 and self._due("score", SCORE_S):
            self._metrics = self._score(live)
        if self._due("state", STATE_EVENT_S):
            self._state = self._state_json(live, self._metrics)
            self.events.publish("state", self._state)
        if self._due("flush", FLUSH_S):
            self._flush()

    def _score(self, live: LiveMission) -> dict[str, Any] | None:
        try:
            return live.flown_metrics().to_json()
        except ValueError:
            return None

    def _state_json(self, live: LiveMission, metrics: dict[str, Any] | None) -> dict[str, Any]:
        here = live.flown[-1] if live.flown else None
        return {
            "vehicle": live.state.to_json(),
            "plan_time_s": None if here is None else here.plan_time_s,
            "north_km": None if here is None else here.north_km,
            "east_km": None if here is None else here.east_km,
            "flown": metrics,
            "link": {
                "status": self.status,
                "age_s": live.link.silent_for_s(),
                "reconnects": self.reconnects,
                "positions": len(live.flown),
                "gaps_s": self.flown_log.gaps_s(live.flown),
            },
        }

    def _apply_next(self, live: LiveMission) -> None:
        try:
            update_id, update, posted_at = self.updates.get_nowait()
        except queue.Empty:
            return
        self.store.update_live_update(update_id, status="applying")
        record = live.apply(update, update_id, since_s=posted_at or None)
        self.store.update_live_update(update_id, status=record.outcome, record=record.to_json())

    def _replanned(self, record: ReplanRecord) -> None:
        # The mission in force first, then the record's event and the update's record: whoever
        # reads either then finds the mission it made (a map that fetched the plan on a splice's
        # event drew the old one when the event came first: seen with the suite on two workers).
        live = self.live
        if live is not None and record.outcome == "spliced":
            self.plan = live.plan
            self.in_force = StoredMission(live.in_force.items, live.in_force.waypoints)
            self.store.update_live_mission(
                self.id, plan=live.plan.model_dump(mode="json"), in_force=self.in_force.to_json()
            )
        elif live is not None and live.plan is not self.plan:  # threats changed, the plan not
            self.plan = live.plan
            self.store.update_live_mission(self.id, plan=live.plan.model_dump(mode="json"))
        self.events.publish("replan", record.to_json())

    def _flush(self) -> None:
        live = self.live
        if live is None:
            return
        self.flown_log.write(live.flown)
        self.store.update_live_mission(self.id, state=self._state)

    # -- updates -----------------------------------------------------------------------------
    def check_update(self, update: MissionUpdate) -> None:
        """Raise :class:`UpdateError` for an update that cannot apply to the plan in force."""
        live = self.live
        now_s = live.plan_time_now_s if live is not None else None
        ahead = first_leg_ahead(self.plan, now_s) if now_s is not None else 0
        apply_update(self.plan.scenario, update, ahead)
