"""Upload jobs: a plan's mission sent to a vehicle from a worker thread, recorded in the store.

Uploads wait on sockets, not the CPU, so a few threads carry them; every state change goes to
the store before anyone is told.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from planner.document import PlanDocument
from service.mavlink.conversion import ConversionError
from service.mavlink.link import MavlinkError
from service.mavlink.upload import ThrottledProgress, UploadRequest, UploadStage, upload_plan
from service.store import Store, UploadRecord

log = logging.getLogger("lowobs.uploads")


class VehicleBusyError(Exception):
    """An upload to this vehicle is queued or running: two at once would mix their items."""

    def __init__(self, connection: str, upload_id: str) -> None:
        super().__init__(
            f"connection: {connection!r} has upload {upload_id!r} in progress; wait for it to "
            "finish (two uploads to one vehicle at once leave it holding a blend of both)"
        )
        self.connection, self.upload_id = connection, upload_id


class UploadQueue:
    """Runs uploads in ``threads`` threads; ``on_finish`` gets (upload id, final status)."""

    def __init__(
        self,
        store: Store,
        threads: int = 4,
        on_finish: Callable[[str, str], None] | None = None,
    ) -> None:
        self.store = store
        self.on_finish = on_finish or (lambda upload_id, status: None)
        self._executor = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="upload")
        #: The upload in progress per vehicle (its connection's normal form), for one at a time.
        self._active: dict[str, str] = {}
        self._lock = threading.Lock()

    def active_upload(self, connection: str) -> str | None:
        """Return the id of the upload queued or running to ``connection``, if any."""
        with self._lock:
            return self._active.get(connection)

    def submit(self, job_id: str, plan: PlanDocument, request: UploadRequest) -> UploadRecord:
        """Record an upload of ``plan`` (the job ``job_id``'s) and start it.

        Raises
        ------
        VehicleBusyError
            While another upload to the same vehicle is queued or running (checked and claimed
            under one lock, so two simultaneous requests cannot both pass).
        """
        with self._lock:
            running = self._active.get(request.connection)
            if running is not None:
                raise VehicleBusyError(request.connection, running)
            upload = self._record(job_id, request)
            self._active[request.connection] = upload.id
        self._executor.submit(self._run, upload.id, plan, request)
        return upload

    def _record(self, job_id: str, request: UploadRequest) -> UploadRecord:
        return self.store.create_upload(
            job_id,
            {
                "connection": request.connection, "profile": request.profile,
                "verify": request.verify, "start": request.start,
                "tolerance_m": request.tolerance_m, "check_envelope": request.check_envelope,
                "arm": request.arm, "geofence": request.geofence, "wind": request.wind,
                "restore_on_failure": request.restore_on_failure, "restart": request.restart,
            },
        )  # fmt: skip

    def _run(self, upload_id: str, plan: PlanDocument, request: UploadRequest) -> None:
        try:
            self._upload(upload_id, plan, request)
        finally:
            with self._lock:
                self._active.pop(request.connection, None)

    def _upload(self, upload_id: str, plan: PlanDocument, request: UploadRequest) -> None:
        self.store.update_upload(upload_id, status="running")

        def progress(stage: UploadStage, done: int, total: int) -> None:
            self.store.update_upload(
                upload_id, progress={"stage": stage, "done": done, "total": total}
            )

        try:
            # Throttled: each store write is a synced transaction; 5 a second follow a transfer.
            outcome = upload_plan(plan, request, ThrottledProgress(progress))
        except (MavlinkError, ConversionError, OSError, ValueError) as exc:
            self.store.update_upload(
                upload_id, status="failed", finished_at=time.time(),
                error=f"{type(exc).__name__}: {exc}",
            )  # fmt: skip
            self.on_finish(upload_id, "failed")
            log.warning("upload failed: %s", exc, extra={"upload_id": upload_id})
            return
        self.store.update_upload(
            upload_id, status="succeeded", finished_at=time.time(), outcome=outcome.to_json()
        )
        self.on_finish(upload_id, "succeeded")
        log.info("upload succeeded", extra={"upload_id": upload_id})

    def shutdown(self) -> None:
        """Stop taking uploads; queued ones are dropped (in-flight ones end with the process)."""
        self._executor.shutdown(wait=False, cancel_futures=True)
