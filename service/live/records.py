"""What a live mission keeps of its re-plans: each one's record, its step timer, the lead they set.

:class:`ReplanRecord` is what became of one update (its outcome, why, each step's wall time);
:class:`Laps` times the steps as they end; :class:`HandoverLead` turns the measured totals into
how far ahead of the vehicle the next handover is placed.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

Outcome = Literal["spliced", "kept", "rejected", "late", "failed"]


@dataclass
class HandoverLead:
    """How far ahead of the vehicle a handover is placed (mission seconds).

    The wall time of the slowest of the last ``window`` re-plans (prediction to verified, or to
    where a late one was given up; until one has been measured, the first guess
    ``first_guess_s`` or the mission's rehearsal, the longer), times ``margin``, at the pace
    the vehicle flies the plan (mission seconds per wall second), and never under ``floor_s``.
    """

    floor_s: float = 30.0
    #: Wall seconds. 2 s x 1.5 covered every pop-up re-plan of 20 bench flights (at most 2.19 s)
    #: and handed fig9's worst case over 34 s earlier than 3 s did (89 % less exposure, not
    #: 85 %); a longer re-plan comes late and is made again
    #: (:meth:`service.live.mission.LiveMission.apply`).
    first_guess_s: float = 2.0
    margin: float = 1.5
    window: int = 5
    measured_s: list[float] = field(default_factory=list)
    #: The rehearsal's wall time (:meth:`service.live.mission.LiveMission.rehearse`), None until
    #: one ran.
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


#: Timings of a record that ran before its try placed the handover: the update's wait in the
#: queue, and the whole of a first try that came late
#: (:meth:`service.live.mission.LiveMission.apply`).
WAITED_STEPS = ("queued", "late try")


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
    #: Every start of each re-planned leg (N as in ``replanned_legs``), as ``leg N <start>:
    #: <IPOPT status>, <iterations>, <cost on the tables>``: which basins the starts found.
    starts: list[str] = field(default_factory=list)

    @property
    def total_s(self) -> float:
        """From the update to the last step (verified, or the step that ended it)."""
        return sum(self.timings_s.values())

    @property
    def own_s(self) -> float:
        """From the handover placed to the last step: what a handover lead must cover.

        Not the wait in the queue nor a late first try (:data:`WAITED_STEPS`): both ran before
        this try placed its handover.
        """
        return sum(v for k, v in self.timings_s.items() if k not in WAITED_STEPS)

    def to_json(self) -> dict[str, Any]:
        """JSON-able data."""
        return {**asdict(self), "total_s": self.total_s}

    def line(self) -> str:
        """One line for a terminal."""
        steps = " ".join(f"{k} {v:.2f}" for k, v in self.timings_s.items())
        head = f"update {self.update_id}: {self.outcome} ({self.reason})"
        return f"{head}; {steps}; total {self.total_s:.2f} s"


class Laps:
    """The wall time of each step of a re-plan (s), each from the end of the one before."""

    def __init__(self) -> None:
        self.timings: dict[str, float] = {}
        self.clock = time.monotonic()

    def __call__(self, step: str) -> None:
        """Record ``step`` as ended now."""
        now = time.monotonic()
        self.timings[step] = now - self.clock
        self.clock = now
