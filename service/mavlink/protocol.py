"""The MAVLink mission protocol, ground-station side: upload, download, clear, set current, start.

Follows https://mavlink.io/en/services/mission.html: MISSION_COUNT, then answer each
MISSION_REQUEST_INT (or legacy MISSION_REQUEST) with MISSION_ITEM_INT until MISSION_ACK. Every
wait is bounded by the spec's timeout (1500 ms) and the last message is re-sent up to 5 times
before :class:`MissionTimeoutError`; a request for an item out of order is simply answered (the
vehicle re-requests what it lost); an error ACK is final and raises :class:`MissionRejectedError`
with the MAV_MISSION_RESULT it carried. ArduPilot NACKs a duplicated item with INVALID_SEQUENCE
and carries on (docs/facts.md), so that result does not end an upload in progress.
"""

from __future__ import annotations

import enum
import math
import statistics
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any

from service.mavlink.dialect import mavlink
from service.mavlink.items import BASE_FRAMES, MissionItem, Profile, read_back
from service.mavlink.link import LinkTimeoutError, MavlinkError, MavlinkLink

#: MAV_MISSION_RESULT, taken from pymavlink's dialect rather than retyped.
MissionResult = enum.IntEnum(  # type: ignore[misc]
    "MissionResult",
    {
        entry.name.removeprefix("MAV_MISSION_"): value
        for value, entry in mavlink.enums["MAV_MISSION_RESULT"].items()
        if not entry.name.endswith("ENUM_END")
    },
)
#: MAV_RESULT (COMMAND_ACK), likewise.
CommandResult = enum.IntEnum(  # type: ignore[misc]
    "CommandResult",
    {
        entry.name.removeprefix("MAV_RESULT_"): value
        for value, entry in mavlink.enums["MAV_RESULT"].items()
        if not entry.name.endswith("ENUM_END")
    },
)


#: Re-sends of one message over a live but lossy link before giving up.
MAX_RESENDS_PER_MESSAGE = 100
#: And for at least this long (s): ArduPilot waits 8 s for an item before it gives an upload up,
#: re-requesting every second, so a vehicle heard but not answering for less may still answer
#: (through 20 % loss two re-requests in a row were lost: 2 s; the 1.5 s budget gave up).
MIN_HEARD_BUDGET_S = 8.0


def _result_name(results: Any, value: int) -> str:
    """Enum member name of a result value, or the number itself if the dialect has none."""
    return str(results(value).name) if value in results._value2member_map_ else str(value)


class MissionError(MavlinkError):
    """Base of the mission-protocol errors."""


class MissionTimeoutError(MissionError):
    """The vehicle stopped answering: the spec's retries are spent."""


class MissionRejectedError(MissionError):
    """The vehicle answered with an error MISSION_ACK (final: its mission is unchanged)."""

    def __init__(self, operation: str, result: int) -> None:
        name = _result_name(MissionResult, result)
        super().__init__(f"{operation}: vehicle rejected with MAV_MISSION_{name} ({result})")
        self.operation = operation
        self.result = result


class MissionProtocolError(MissionError):
    """The vehicle broke the protocol (e.g. asked for an item beyond the count)."""


class CommandRejectedError(MissionError):
    """A COMMAND_LONG came back with a result other than ACCEPTED."""

    def __init__(self, command: int, result: int) -> None:
        name = _result_name(CommandResult, result)
        super().__init__(f"command {command}: vehicle answered MAV_RESULT_{name} ({result})")
        self.command = command
        self.result = result


class VerificationError(MissionError):
    """The mission read back differs from the one uploaded."""


@dataclass(frozen=True)
class ProtocolTimeouts:
    """The spec's timing: 1500 ms for a reply, 250 ms per requested item, 5 retries."""

    reply_s: float = 1.5
    item_s: float = 0.25
    retries: int = 5
    #: Wait for an item's answer from the measured round trip (:class:`RoundTripTimer`), at least
    #: ``min_item_s`` and at most the spec's ``item_s``; False: always ``item_s``.
    adaptive: bool = True
    min_item_s: float = 0.01

    def __post_init__(self) -> None:
        if not (self.reply_s > 0 and self.item_s > 0):
            raise ValueError(
                f"timeouts: got reply_s={self.reply_s}, item_s={self.item_s}, expected > 0"
            )
        if self.retries < 0:
            raise ValueError(f"retries: got {self.retries}, expected >= 0")
        if not 0 < self.min_item_s <= self.item_s:
            raise ValueError(
                f"min_item_s: got {self.min_item_s}, expected in (0, item_s = {self.item_s}]"
            )


class RoundTripTimer:
    """The item timeout from measured round trips: three times their recent median, clamped.

    A lost datagram then costs a few round trips instead of the spec's fixed 250 ms, while a slow
    link (a telemetry radio) still gets up to the spec's value. The median, not RFC 6298's mean
    and deviation: on a lossy, reordering link the tail is packets held back (seen with the
    seeded relay: a request held until the next telemetry datagram, 100 ms and more), and a
    timeout pulled up by that tail waits out what a re-send would fix (RFC 6298's SRTT + 4 RTTVAR
    climbed to the 250 ms ceiling there). Only exchanges answered without a re-send are measured
    (Karn's rule).
    """

    WINDOW = 32
    FACTOR = 3.0

    def __init__(self, timeouts: ProtocolTimeouts) -> None:
        self.timeouts = timeouts
        self.samples_s: deque[float] = deque(maxlen=self.WINDOW)

    def measured(self, rtt_s: float) -> None:
        """Take one round-trip sample."""
        self.samples_s.append(rtt_s)

    @property
    def item_timeout_s(self) -> float:
        """How long to wait for an item's answer before re-sending it."""
        t = self.timeouts
        if not t.adaptive or not self.samples_s:
            return t.item_s
        return min(max(self.FACTOR * statistics.median(self.samples_s), t.min_item_s), t.item_s)


#: After an INVALID_SEQUENCE NACK, how many items beyond the last one requested are sent.
PUSH_WINDOW = 3


@dataclass
class TransferReport:
    """What a transfer took."""

    items: int
    resends: int = 0
    duplicate_requests: int = 0
    #: Items sent unrequested after an INVALID_SEQUENCE NACK (a lost request, on ArduPilot).
    pushed: int = 0
    duration_s: float = 0.0
    log: list[str] = field(default_factory=list)


#: Called with (items done, items in all) during a transfer.
TransferProgress = Callable[[int, int], None]


class MissionClient:
    """Ground-station side of the mission protocol on one :class:`MavlinkLink`.

    The link's target system/component must be set (``link.wait_heartbeat()``).
    """

    def __init__(
        self,
        link: MavlinkLink,
        timeouts: ProtocolTimeouts | None = None,
        mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
    ) -> None:
        self.link = link
        self.timeouts = timeouts or ProtocolTimeouts()
        self.mission_type = mission_type
        #: Round trips measured on this link, shared by every transfer of this client.
        self.timer = RoundTripTimer(self.timeouts)

    @property
    def _target(self) -> tuple[int, int]:
        return self.link.target_system, self.link.target_component

    def _exchange(
        self,
        operation: str,
        resend: Callable[[], None],
        awaited: Sequence[str],
        timeout_s: float,
        report: TransferReport,
        spec_timeout_s: float | None = None,
    ) -> Any:
        """Wait for one of ``awaited``, re-sending via ``resend`` on each timeout.

        ``timeout_s`` is the wait while the vehicle is heard (the measured one, see
        :class:`RoundTripTimer`); once it has been silent for ``reply_s`` the wait is the spec's,
        ``spec_timeout_s`` (default ``timeout_s``). A timeout spends one of the spec's retries
        only while the vehicle is silent; while its heartbeats and telemetry keep coming, a
        timeout means a lost datagram, and the message is re-sent without spending a retry, up to
        :data:`MAX_RESENDS_PER_MESSAGE` times and for at least ``retries + 1`` spec timeouts and
        :data:`MIN_HEARD_BUDGET_S`. A silent vehicle therefore fails after ``retries + 1`` spec
        timeouts, as the spec says, and a lossy link is ridden out.
        """
        spec_s = timeout_s if spec_timeout_s is None else spec_timeout_s
        silent_timeouts = 0
        resends = 0
        started = time.monotonic()
        while True:
            silent = self.link.silent_for_s() >= self.timeouts.reply_s
            try:
                return self.link.recv(awaited, spec_s if silent else timeout_s)
            except LinkTimeoutError:
                if self.link.silent_for_s() >= self.timeouts.reply_s:
                    silent_timeouts += 1
                if silent_timeouts > self.timeouts.retries:
                    raise MissionTimeoutError(
                        f"{operation}: no {'/'.join(awaited)} from system {self._target[0]}: "
                        f"silent through {self.timeouts.retries} retries of {spec_s:.3g} s"
                    ) from None
                resends += 1
                budget_s = max((self.timeouts.retries + 1) * spec_s, MIN_HEARD_BUDGET_S)
                heard = self.link.silent_for_s() < self.timeouts.reply_s
                if (
                    heard
                    and resends > MAX_RESENDS_PER_MESSAGE
                    and time.monotonic() - started > budget_s
                ):
                    raise MissionTimeoutError(
                        f"{operation}: no {'/'.join(awaited)} from system {self._target[0]} "
                        f"after {MAX_RESENDS_PER_MESSAGE} re-sends (the vehicle is heard but "
                        "does not answer)"
                    ) from None
                report.resends += 1
                resend()

    def _send_item(self, item: MissionItem) -> None:
        ts, tc = self._target
        self.link.send(
            "mission_item_int", ts, tc, item.seq, item.frame, item.command, item.current,
            item.autocontinue, item.param1, item.param2, item.param3, item.param4,
            item.x, item.y, item.z, self.mission_type,
        )  # fmt: skip

    def upload(
        self, items: Sequence[MissionItem], progress: TransferProgress | None = None
    ) -> TransferReport:
        """Upload ``items`` (seq 0..n-1) and return when the vehicle has ACCEPTED them.

        Raises
        ------
        MissionRejectedError
            Error ACK (NO_SPACE, UNSUPPORTED_FRAME, ...): the vehicle keeps its old mission.
        MissionTimeoutError
            The vehicle fell silent for longer than the retry budget.
        """
        for i, item in enumerate(items):
            if item.seq != i:
                raise ValueError(f"items[{i}].seq: got {item.seq}, expected {i}")
        ts, tc = self._target
        count = len(items)
        report = TransferReport(count)
        started = time.monotonic()
        send_count = partial(self.link.send, "mission_count", ts, tc, count, self.mission_type)
        send_count()
        served: set[int] = set()  # the items the vehicle has requested
        sent_at_s: dict[int, float] = {}  # the last send of each item, re-sends included
        pushed_at_s: dict[int, float] = {}  # items sent unrequested, after a NACK
        last_push_s = -math.inf
        # The latest item requested: what the re-send timer repeats (-1: the count).
        awaited_seq = -1

        def send_item(item: MissionItem) -> None:
            self._send_item(item)
            sent_at_s[item.seq] = time.monotonic()

        def resend() -> None:
            if awaited_seq < 0:
                send_count()
            else:
                send_item(items[awaited_seq])
            # The last item pushed: the vehicle may hold every item and its ACK be lost; the
            # repeated last item draws the ACK again where the vehicle re-sends it (PX4, mock).
            if count - 1 in pushed_at_s and count - 1 not in served:
                send_item(items[count - 1])

        awaited = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
        wait_s, spec_s = self.timeouts.reply_s, self.timeouts.reply_s
        sent_at, last_seq = time.monotonic(), None  # the count's answer is not a round trip
        while True:
            # After an item the wait is the per-item timeout (from the measured round trip) and
            # the item is re-sent when it expires: the vehicle re-requests too, so one lost
            # datagram costs one short timeout rather than the vehicle's whole retry budget.
            resends_before = report.resends
            msg = self._exchange("upload", resend, awaited, wait_s, report, spec_s)
            # A round trip is an item answered by the next request (or the ACK), without a
            # re-send (Karn's rule) and without a duplicate or stale request in between.
            if report.resends == resends_before and last_seq is not None:
                if (
                    msg.type == mavlink.MAV_MISSION_ACCEPTED
                    if msg.get_type() == "MISSION_ACK"
                    else int(msg.seq) == last_seq + 1 and int(msg.seq) not in served
                ):
                    self.timer.measured(time.monotonic() - sent_at)
                    last_seq = None  # one sample per send
            if getattr(msg, "mission_type", 0) != self.mission_type:
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                    if count == 0 or count - 1 in served or count - 1 in pushed_at_s:
                        report.duration_s = time.monotonic() - started
                        return report
                    raise MissionProtocolError(
                        f"upload: ACCEPTED after {len(served)} of {count} items"
                    )
                if msg.type == mavlink.MAV_MISSION_INVALID_SEQUENCE and served:
                    # ArduPilot NACKs an item it did not ask for and re-requests a lost request
                    # only after 1 s. The NACK most often answers our re-send of an item it
                    # already holds: it waits for a later one, which we cannot tell (a pushed
                    # item may have been taken, its request lost), so the few after the last
                    # one requested go now, in order and unrequested (it takes any item whose
                    # seq it expects). At most once per re-send period.
                    first = max(served) + 1
                    now = time.monotonic()
                    if first < count and now - last_push_s >= self.timer.item_timeout_s:
                        last_push_s = now
                        for seq in range(first, min(first + PUSH_WINDOW, count)):
                            pushed_at_s[seq] = now
                            send_item(items[seq])
                            report.pushed += 1
                        report.log.append(f"INVALID_SEQUENCE NACK: items from {first} pushed")
                    continue
                raise MissionRejectedError("upload", int(msg.type))
            seq = int(msg.seq)
            if not 0 <= seq < count:
                raise MissionProtocolError(f"upload: vehicle requested item {seq} of {count}")
            if seq in served or seq in pushed_at_s:
                report.duplicate_requests += seq in served
                if time.monotonic() - sent_at_s[seq] < self.timeouts.item_s:
                    # Sent within the vehicle's shortest re-request time: the item is on its
                    # way and this request crossed it (or a push), or echoes a re-send (a
                    # vehicle that re-requests on a duplicate). Answering it again would send
                    # every later item twice; a lost item is re-sent by our own timer.
                    report.log.append(f"request for item {seq} again, just sent: not re-sent")
                    # All the same it is the item the vehicle waits for: the one our timer
                    # re-sends, counting from its last send.
                    served.add(seq)
                    awaited_seq = max(awaited_seq, seq)  # never back to an earlier item
                    in_flight_s = time.monotonic() - sent_at_s[seq]
                    wait_s = max(self.timer.item_timeout_s - in_flight_s, 1e-3)
                    continue
            served.add(seq)
            item = items[seq]
            send_item(item)
            # A late request for an earlier item is answered, once: the timer stays ahead.
            awaited_seq = max(awaited_seq, seq)
            sent_at, last_seq = time.monotonic(), seq
            wait_s, spec_s = self.timer.item_timeout_s, self.timeouts.item_s
            if progress:
                progress(len(served), count)

    def count(self, operation: str = "count", close: bool = True) -> int:
        """Return how many items the vehicle holds (MISSION_REQUEST_LIST -> MISSION_COUNT).

        With ``close`` the read transfer this opens is ended at once with MISSION_ACK, as the
        spec's download ends; :meth:`download` leaves it open and goes on to request each item.
        """
        ts, tc = self._target
        report = TransferReport(0)

        def request_list() -> None:
            self.link.send("mission_request_list", ts, tc, self.mission_type)

        request_list()
        while True:
            msg = self._exchange(
                operation, request_list, ("MISSION_COUNT",), self.timeouts.reply_s, report
            )
            if getattr(msg, "mission_type", 0) == self.mission_type:
                break
        if close:
            self.link.send("mission_ack", ts, tc, mavlink.MAV_MISSION_ACCEPTED, self.mission_type)
        return int(msg.count)

    def download(self, progress: TransferProgress | None = None) -> list[MissionItem]:
        """Read the vehicle's mission back (MISSION_REQUEST_LIST, then each item by seq)."""
        ts, tc = self._target
        report = TransferReport(0)
        count = self.count("download", close=False)
        items: list[MissionItem] = []
        for seq in range(count):

            def request(seq: int = seq) -> None:
                self.link.send("mission_request_int", ts, tc, seq, self.mission_type)

            request()
            sent_at, resends_before = time.monotonic(), report.resends
            while True:
                msg = self._exchange(
                    "download", request, ("MISSION_ITEM_INT",), self.timer.item_timeout_s,
                    report, self.timeouts.item_s,
                )  # fmt: skip
                if int(msg.seq) == seq and getattr(msg, "mission_type", 0) == self.mission_type:
                    break
            if report.resends == resends_before:  # Karn: only an answer to a single send
                self.timer.measured(time.monotonic() - sent_at)
            items.append(MissionItem.of(msg))
            if progress:
                progress(seq + 1, count)
        self.link.send("mission_ack", ts, tc, mavlink.MAV_MISSION_ACCEPTED, self.mission_type)
        return items

    def clear(self) -> None:
        """Delete the vehicle's mission (MISSION_CLEAR_ALL, ACK expected)."""
        ts, tc = self._target
        report = TransferReport(0)

        def send() -> None:
            self.link.send("mission_clear_all", ts, tc, self.mission_type)

        send()
        while True:
            msg = self._exchange("clear", send, ("MISSION_ACK",), self.timeouts.reply_s, report)
            if getattr(msg, "mission_type", 0) != self.mission_type:
                continue
            if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                raise MissionRejectedError("clear", int(msg.type))
            return

    def command(self, command: int, *params: float) -> None:
        """Send COMMAND_LONG ``command`` and wait for its COMMAND_ACK (ACCEPTED or raise)."""
        ts, tc = self._target
        args = [float(p) for p in params] + [0.0] * (7 - len(params))
        report = TransferReport(0)
        confirmation = 0

        def send() -> None:
            nonlocal confirmation
            self.link.send("command_long", ts, tc, command, confirmation, *args)
            confirmation = min(confirmation + 1, 255)

        send()
        while True:
            msg = self._exchange(
                f"command {command}", send, ("COMMAND_ACK",), self.timeouts.reply_s, report
            )
            if int(msg.command) != command:
                continue
            if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
                continue
            if msg.result != mavlink.MAV_RESULT_ACCEPTED:
                raise CommandRejectedError(command, int(msg.result))
            return

    def arm(self, timeout_s: float = 30.0) -> None:
        """Arm the vehicle (MAV_CMD_COMPONENT_ARM_DISARM), retrying while pre-arm checks refuse.

        An autopilot refuses to arm until its checks pass (GPS, EKF): seconds after boot. The
        last refusal is raised once ``timeout_s`` has passed.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                return
            except CommandRejectedError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(1.0)

    def set_current(self, seq: int) -> None:
        """Make item ``seq`` the current one (MAV_CMD_DO_SET_MISSION_CURRENT)."""
        self.command(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, seq)

    def start(self, first: int = 0, last: int = 0) -> None:
        """Start the mission (MAV_CMD_MISSION_START; first/last 0 = the whole mission)."""
        self.command(mavlink.MAV_CMD_MISSION_START, first, last)


def compare_missions(
    sent: Sequence[MissionItem], received: Sequence[MissionItem], profile: Profile | None = None
) -> list[str]:
    """Differences between a mission sent and one read back, item by item (empty if they agree).

    What was sent is first put in the form the autopilot of ``profile`` reads it back in
    (:func:`service.mavlink.items.read_back`: on ArduPilot frames without INT, the acceptance
    radius in whole metres, and seq 0, its own home, not compared). Frames compare as the frame
    they are (6 and 3 are one frame), positions to 1 degE7 (a client may truncate instead of
    rounding, docs/facts.md), params and z as float32 (relative 1e-6), everything else exactly.
    """
    if len(sent) != len(received):
        return [f"count: sent {len(sent)}, vehicle holds {len(received)}"]
    problems: list[str] = []
    for original, b in zip(sent, received, strict=True):
        if profile == "ardupilot" and original.seq == 0 and original.mission_type == 0:
            continue  # the vehicle's own home
        a = read_back(profile, original)
        for name in ("seq", "command", "autocontinue", "mission_type"):
            if getattr(a, name) != getattr(b, name):
                problems.append(
                    f"item {a.seq}.{name}: sent {getattr(a, name)}, got {getattr(b, name)}"
                )
        if BASE_FRAMES.get(a.frame, a.frame) != BASE_FRAMES.get(b.frame, b.frame):
            problems.append(f"item {a.seq}.frame: sent {original.frame}, got {b.frame}")
        for name in ("param1", "param2", "param3", "param4", "z"):
            x, y = getattr(a, name), getattr(b, name)
            if not (math.isnan(x) and math.isnan(y)) and not math.isclose(
                x, y, rel_tol=1e-6, abs_tol=1e-6
            ):
                problems.append(f"item {a.seq}.{name}: sent {getattr(original, name)!r}, got {y!r}")
        tolerance = 1 if a.is_global else 0
        for name in ("x", "y"):
            if abs(getattr(a, name) - getattr(b, name)) > tolerance:
                problems.append(
                    f"item {a.seq}.{name}: sent {getattr(a, name)}, got {getattr(b, name)}"
                )
    return problems


def verify(
    client: MissionClient,
    sent: Sequence[MissionItem],
    profile: Profile | None = None,
    progress: TransferProgress | None = None,
) -> list[MissionItem]:
    """Download the vehicle's mission and raise :class:`VerificationError` if it differs.

    "Differs" as :func:`compare_missions` says for the autopilot of ``profile``: the vehicle
    holds this mission, in the form that autopilot stores it. ``progress`` follows the download.
    """
    received = client.download(progress)
    problems = compare_missions(sent, received, profile)
    if problems:
        shown = "; ".join(problems[:5])
        raise VerificationError(f"readback differs in {len(problems)} place(s): {shown}")
    return received
