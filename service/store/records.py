"""What the store holds, and the interface every store implements.

It holds jobs, uploads, live missions and their updates and tracks.

Several service replicas may share one store (Postgres). Each opens it with its own
``replica_id``: the jobs it claims, the uploads and live missions it starts carry that id as
their ``owner``, and it writes a heartbeat. Work whose owner stopped beating (killed, or gone)
is taken over by a live replica; the taking is one row-locked statement, so two replicas can
never both take the same job.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled", "timed_out"]
UploadStatus = Literal["queued", "running", "succeeded", "failed"]
FINAL_JOB_STATUSES: frozenset[str] = frozenset({"succeeded", "failed", "cancelled", "timed_out"})
#: A job interrupted (its replica restarted or died) this many times is not tried again.
MAX_ATTEMPTS = 2

LiveStatus = Literal[
    "starting", "flying", "reconnecting", "complete", "stopped", "failed", "diverged"
]
#: A live mission in one of these states has a thread following its vehicle (or will, after a
#: restart); the others are over and keep only their record.
ACTIVE_LIVE_STATUSES: frozenset[str] = frozenset({"starting", "flying", "reconnecting"})


@dataclass
class JobRecord:
    """One planning job as stored."""

    id: str
    status: JobStatus
    scenario: dict[str, Any]
    created_at: float
    attempts: int = 0
    started_at: float | None = None
    finished_at: float | None = None
    progress: dict[str, Any] = field(default_factory=dict)
    result: dict[str, Any] | None = None
    error: str | None = None
    #: The solver's own output during the job (its last 64 KiB), never the service's log.
    solver_output: str | None = None
    #: The replica running the job (None while it is queued).
    owner: str | None = None
    #: A cancel asked of a replica other than the one running the job, for that one to act on.
    cancel_requested: bool = False


@dataclass
class UploadRecord:
    """One upload of a job's mission to a vehicle."""

    id: str
    job_id: str
    status: UploadStatus
    request: dict[str, Any]
    created_at: float
    finished_at: float | None = None
    outcome: dict[str, Any] | None = None
    error: str | None = None
    #: The transfer under way: {"stage", "done", "total"} ({} before the first item).
    progress: dict[str, Any] = field(default_factory=dict)
    #: The replica sending it.
    owner: str | None = None


@dataclass
class LiveMissionRecord:
    """One live mission: a vehicle flying a plan, followed and re-planned by the service.

    ``plan`` is the plan in force, ``in_force`` the items and waypoints the vehicle holds for it
    (None until the first upload was verified), ``state`` the last telemetry summary.
    """

    id: str
    job_id: str
    status: LiveStatus
    request: dict[str, Any]
    created_at: float
    plan: dict[str, Any]
    in_force: dict[str, Any] | None = None
    state: dict[str, Any] = field(default_factory=dict)
    finished_at: float | None = None
    error: str | None = None
    #: The replica following the vehicle.
    owner: str | None = None


@dataclass
class LiveUpdateRecord:
    """One threat or route update of a live mission, and what its re-plan came to."""

    id: str
    mission_id: str
    status: str
    body: dict[str, Any]
    created_at: float
    record: dict[str, Any] | None = None


BatchStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]
FINAL_BATCH_STATUSES: frozenset[str] = frozenset({"succeeded", "failed", "cancelled"})


@dataclass
class BatchRecord:
    """One batch study: a scenario, its variations, and how far planning them has come.

    Its table's rows are kept apart (:meth:`Store.batch_rows`), one per planned variant, as they
    come: a batch taken over after a restart plans only the variants it lacks.
    """

    id: str
    status: BatchStatus
    #: {"scenario": ..., "variations": ...} as posted.
    request: dict[str, Any]
    created_at: float
    started_at: float | None = None
    finished_at: float | None = None
    #: {"done", "total", "failed"} variants.
    progress: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] | None = None
    #: Variant 0's whole plan (the nominal route the others are scored on).
    nominal_plan: dict[str, Any] | None = None
    error: str | None = None
    owner: str | None = None
    cancel_requested: bool = False


@dataclass(frozen=True)
class Recovery:
    """What :meth:`Store.recover` did with the work of replicas that stopped."""

    #: Jobs put back in the queue (tried fewer than :data:`MAX_ATTEMPTS` times).
    requeued: list[str]
    #: Jobs failed, interrupted too often.
    failed: list[str]
    #: Uploads failed: whether the vehicle took the mission is unknown.
    uploads_failed: list[str]
    #: Batches put back in the queue (their planned rows kept).
    batches_requeued: list[str] = field(default_factory=list)


#: One flown position: (time.time(), plan time s, north km, east km, v north km/s, v east km/s,
#: current item, the vehicle's clock s or None).
FlownRow = tuple[float, float, float, float, float, float, int, float | None]


class StoreIntegrityError(RuntimeError):
    """The store is missing, emptied, damaged, foreign or from a newer lowobs."""


class Store(Protocol):
    """What the service needs from persistence."""

    #: This process's id: the owner of what it claims and starts.
    replica_id: str
    #: The store is shared between replicas (so another replica's heartbeat is believed).
    shared: bool

    def close(self) -> None:
        """Release the store's connections."""

    def describe(self) -> str:
        """Where the store is and at which schema (no password)."""

    def create_job(self, scenario: dict[str, Any]) -> JobRecord:
        """Persist a new queued job."""

    def get_job(self, job_id: str) -> JobRecord | None:
        """Return a job, or None."""

    def update_job(self, job_id: str, **fields: Any) -> None:
        """Change some fields of a job."""

    def jobs_with_status(self, *statuses: str) -> list[JobRecord]:
        """Return the jobs in these states, oldest first."""

    def queued_job_ids(self, created_before: float) -> list[str]:
        """Return the ids of the jobs queued since before ``created_before``, oldest first."""

    def claim_job(self, job_id: str) -> JobRecord | None:
        """Make a queued job this replica's running job; None if it is not queued (any more)."""

    def release_job(self, job_id: str) -> bool:
        """Queue again a job running here whose worker died; False if it is not running here."""

    def finish_job(
        self, job_id: str, status: str, result: dict[str, Any] | None, error: str | None
    ) -> bool:
        """End a job queued or run by this replica; False if it is neither (taken over)."""

    def cancel_job(self, job_id: str) -> Literal["cancelled", "requested"] | None:
        """Cancel a queued job, or ask its replica to stop a running one; None: neither."""

    def cancel_requests(self) -> list[str]:
        """Return the ids of this replica's running jobs that a cancel was asked for."""

    def create_upload(self, job_id: str, request: dict[str, Any]) -> UploadRecord:
        """Persist a new queued upload."""

    def get_upload(self, upload_id: str) -> UploadRecord | None:
        """Return an upload, or None."""

    def update_upload(self, upload_id: str, **fields: Any) -> None:
        """Change some fields of an upload."""

    def uploads_of(self, job_id: str) -> list[UploadRecord]:
        """Return a job's uploads, oldest first."""

    def create_live_mission(
        self, job_id: str, request: dict[str, Any], plan: dict[str, Any]
    ) -> LiveMissionRecord:
        """Persist a new live mission (status ``starting``)."""

    def get_live_mission(self, mission_id: str) -> LiveMissionRecord | None:
        """Return a live mission, or None."""

    def update_live_mission(self, mission_id: str, **fields: Any) -> None:
        """Change some fields of a live mission."""

    def live_missions_with_status(self, *statuses: str) -> list[LiveMissionRecord]:
        """Return the live missions in these states, oldest first."""

    def claim_live_missions(self, stale_after_s: float) -> list[LiveMissionRecord]:
        """Take over the active live missions of replicas that stopped; return them."""

    def create_live_update(self, mission_id: str, body: dict[str, Any]) -> LiveUpdateRecord:
        """Persist a new update of a live mission (status ``queued``)."""

    def update_live_update(self, update_id: str, **fields: Any) -> None:
        """Change some fields of an update."""

    def live_updates_of(self, mission_id: str) -> list[LiveUpdateRecord]:
        """Return a live mission's updates, oldest first."""

    def append_flown(self, mission_id: str, rows: list[FlownRow]) -> None:
        """Append flown positions to a live mission's track."""

    def flown_of(self, mission_id: str) -> list[FlownRow]:
        """Return a live mission's flown positions, in the order heard."""

    def create_batch(self, request: dict[str, Any]) -> BatchRecord:
        """Persist a new queued batch."""

    def get_batch(self, batch_id: str) -> BatchRecord | None:
        """Return a batch, or None."""

    def update_batch(self, batch_id: str, **fields: Any) -> None:
        """Change some fields of a batch."""

    def batches_with_status(self, *statuses: str) -> list[BatchRecord]:
        """Return the batches in these states, oldest first."""

    def claim_batch(self, batch_id: str) -> BatchRecord | None:
        """Make a queued batch this replica's running one; None if it is not queued (any more)."""

    def cancel_batch(self, batch_id: str) -> Literal["cancelled", "requested"] | None:
        """Cancel a queued batch, or flag a running one for its replica; None: neither."""

    def add_batch_row(self, batch_id: str, variant: int, row: dict[str, Any]) -> None:
        """Keep the table row of one planned variant (a second one for it is ignored)."""

    def replace_batch_rows(self, batch_id: str, rows: list[dict[str, Any]]) -> None:
        """Write a batch's finished table over its rows."""

    def batch_rows(self, batch_id: str) -> list[dict[str, Any]]:
        """Return a batch's rows, by variant."""

    def heartbeat(self) -> None:
        """Say this replica is alive (its work is not to be taken over)."""

    def leave(self) -> None:
        """Say this replica stopped: what it left running may be taken over at once."""

    def recover(self, stale_after_s: float) -> Recovery:
        """Take over the jobs and uploads of replicas silent for ``stale_after_s`` or gone."""
