"""Planning jobs: a bounded queue in front of long-lived workers.

Solves are CPU-bound, so they run outside the event loop, each worker a separate process (spawned,
so no lock or thread of the server is inherited; or a Ray actor, :mod:`service.ray_workers`) that
keeps its compiled NLPs between jobs. The pool claims a job in the store (one replica of several
gets it) and hands it to an idle worker over a pipe, then reads its progress back. Cancellation
and the per-job time limit are cooperative first (the worker checks a flag and its deadline at
every multi-start) and enforced after a grace period by ending the worker, which is then
replaced; a worker that dies mid-job has its job queued again once. Every state change goes to
the store before anyone is told.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import multiprocessing.connection as mpc
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Literal

from service.store import MAX_ATTEMPTS, STORE_ERRORS, Store
from service.workers import local_worker_main

log = logging.getLogger("lowobs.jobs")
#: Seconds a worker gets to stop on its own after a cancel or its time limit before it is killed.
GRACE_S = 15.0
#: How often the pool looks in the store for queued jobs it does not hold and for cancels asked
#: of other replicas (s).
SCAN_S = 1.0
#: Back-off of store retries: first wait, growth, longest wait.
STORE_RETRY_FIRST_S, STORE_RETRY_GROWTH, STORE_RETRY_MAX_S = 0.1, 2.0, 5.0


class QueueFullError(Exception):
    """No room for another job; retry after ``retry_after_s``."""

    def __init__(self, retry_after_s: int) -> None:
        super().__init__(f"the planning queue is full; retry after {retry_after_s} s")
        self.retry_after_s = retry_after_s


@dataclass
class _Worker:
    process: Any
    conn: mpc.Connection
    cancel: Any
    job_id: str | None = None
    #: The job's starts so far, this one included.
    attempts: int = 0
    started: float = 0.0
    time_limit_s: float = 0.0
    stop_requested: float | None = None
    #: Why the parent asked the worker to stop: "cancelled" (a person) or "timed_out".
    stop_reason: str = "cancelled"


class PlanningPool:
    """Queue + workers. Start with :meth:`start`, stop with :meth:`shutdown`.

    Parameters
    ----------
    store
        Where jobs live; the pool reads queued jobs from it on start (after recovery).
    workers, queue_size, time_limit_s
        Workers, jobs that may wait beyond those running, per-job limit.
    on_change
        Called (job id, new status) after each status change is stored (metrics, logs).
    executor
        Where the workers run: local processes, or actors on a Ray cluster
        (:mod:`service.ray_workers`). A worker that dies mid-job has its job queued again once.
    """

    def __init__(
        self,
        store: Store,
        workers: int,
        queue_size: int,
        time_limit_s: float,
        on_change: Callable[[str, str], None] | None = None,
        executor: Literal["local", "ray"] = "local",
    ) -> None:
        self.store = store
        self.executor = executor
        self.n_workers = workers
        self.queue_size = queue_size
        self.time_limit_s = time_limit_s
        self.on_change = on_change or (lambda job_id, status: None)
        self._ctx = mp.get_context("spawn")
        self._queue: deque[str] = deque()
        self._lock = threading.Lock()
        self._workers: list[_Worker] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="planning-pool", daemon=True)
        self._recent_s: deque[float] = deque(maxlen=20)
        #: The store error the pool is riding out, or None (``/readyz`` reports it).
        self.store_error: str | None = None
        #: Places held by :meth:`admission` for jobs being stored.
        self._reserved = 0
        self._scanned = 0.0

    # -- lifecycle -------------------------------------------------------------------------------
    def _spawn(self) -> _Worker:
        if self.executor == "ray":
            from service.ray_workers import RayWorker

            actor = RayWorker()
            return _Worker(actor.process, actor.conn, actor.cancel)
        parent, child = self._ctx.Pipe()
        cancel = self._ctx.Event()
        process = self._ctx.Process(
            target=local_worker_main, args=(child, cancel), name="lowobs-planner", daemon=True
        )
        process.start()
        child.close()
        return _Worker(process, parent, cancel)

    def start(self) -> None:
        """Start the workers and queue every job the store holds as queued."""
        self._workers = [self._spawn() for _ in range(self.n_workers)]
        with self._lock:
            self._queue.extend(self.store.queued_job_ids(time.time()))
        self._thread.start()

    def shutdown(self) -> None:
        """Stop dispatching and end the workers (running jobs stay 'running' for recovery)."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        for worker in self._workers:
            try:
                worker.conn.send(None)
            except OSError:
                pass
            worker.process.join(timeout=2.0)
            if worker.process.is_alive():
                worker.process.terminate()
                worker.process.join(timeout=2.0)

    @property
    def ready(self) -> bool:
        """Every worker process is alive, the loop runs, and the store takes its writes."""
        return (
            bool(self._workers)
            and all(w.process.is_alive() for w in self._workers)
            and self._thread.is_alive()
            and self.store_error is None
        )

    def _stored(self, what: str, write: Callable[[], Any]) -> Any:
        """Do one store operation, retrying with back-off while the store fails (never raising).

        A result read from a worker's pipe exists nowhere else: it is written or waited for.
        """
        delay_s = STORE_RETRY_FIRST_S
        while True:
            try:
                result = write()
            except STORE_ERRORS as exc:
                if self.store_error is None:
                    log.error("store failing, retrying: %s", exc, extra={"operation": what})
                self.store_error = f"{what}: {type(exc).__name__}: {exc}"
                if self._stop.wait(delay_s):
                    return None
                delay_s = min(delay_s * STORE_RETRY_GROWTH, STORE_RETRY_MAX_S)
                continue
            if self.store_error is not None:
                log.warning("store recovered", extra={"operation": what})
                self.store_error = None
            return result

    # -- queue -----------------------------------------------------------------------------------
    def depth(self) -> tuple[int, int]:
        """(queued, running) job counts."""
        with self._lock:
            return len(self._queue), sum(w.job_id is not None for w in self._workers)

    @contextmanager
    def admission(self) -> Iterator[None]:
        """Hold a place in the queue while the caller stores its job, then :meth:`submit` it.

        The check and the claim are one step under the pool's lock, so simultaneous requests
        cannot all see room (60 at once against a queue of 2 admitted 15 when they were two
        steps). The place is released when the block ends; a submitted job holds its own.

        Raises
        ------
        QueueFullError
            When no job can be accepted now.
        """
        with self._lock:
            queued = len(self._queue) + self._reserved
            running = sum(w.job_id is not None for w in self._workers)
            idle = (len(self._workers) or self.n_workers) - running
            if queued >= self.queue_size + idle:
                recent = sorted(self._recent_s)
                typical = recent[len(recent) // 2] if recent else 5.0
                raise QueueFullError(max(1, round(typical * (queued + 1) / self.n_workers)))
            self._reserved += 1
        try:
            yield
        finally:
            with self._lock:
                self._reserved -= 1

    def submit(self, job_id: str) -> None:
        """Queue a job the store already holds as queued."""
        with self._lock:
            self._queue.append(job_id)

    def cancel(self, job_id: str) -> bool:
        """Cancel a queued or running job, wherever it runs; False if it is neither.

        A job queued anywhere is cancelled in the store at once (one statement: it cannot be
        claimed as well); one running here is stopped; one running on another replica is flagged
        in the store, and that replica stops it within :data:`SCAN_S`.
        """
        with self._lock:
            for worker in self._workers:
                if worker.job_id == job_id:
                    worker.cancel.set()
                    worker.stop_requested, worker.stop_reason = time.monotonic(), "cancelled"
                    return True
            if job_id in self._queue:
                self._queue.remove(job_id)
        outcome = self.store.cancel_job(job_id)
        if outcome == "cancelled":
            self.on_change(job_id, "cancelled")
        return outcome is not None

    # -- the loop --------------------------------------------------------------------------------
    def _finish(
        self, job_id: str, status: str, result: Any = None, error: str | None = None
    ) -> None:
        finished = self._stored(
            "finish job", lambda: self.store.finish_job(job_id, status, result, error)
        )
        if finished:
            self.on_change(job_id, status)
        elif finished is not None:
            log.warning("job was taken over by another replica; its result here is dropped",
                        extra={"job_id": job_id, "status": status})  # fmt: skip

    def _dispatch(self) -> None:
        with self._lock:
            for worker in self._workers:
                # A dead worker takes nothing: the loop replaces it first (its job was lost).
                while worker.job_id is None and self._queue and worker.process.is_alive():
                    job_id = self._queue.popleft()
                    try:  # under the lock: a failing store puts the job back, no retry here
                        job = self.store.claim_job(job_id)
                    except STORE_ERRORS as exc:
                        self._queue.appendleft(job_id)
                        self.store_error = f"dispatch: {type(exc).__name__}: {exc}"
                        return
                    if job is None:  # cancelled, or claimed by another replica
                        continue
                    self.on_change(job_id, "running")
                    worker.job_id, worker.started = job_id, time.monotonic()
                    worker.attempts = job.attempts
                    worker.time_limit_s, worker.stop_requested = self.time_limit_s, None
                    worker.stop_reason = "cancelled"
                    # Cleared here, not in the worker: a cancel that arrives while the worker is
                    # still starting up must not be wiped when it picks the job up.
                    worker.cancel.clear()
                    worker.conn.send((job_id, job.scenario, self.time_limit_s))

    def _scan(self) -> None:
        """Look in the store for what other replicas left here: queued jobs, cancel requests.

        A job posted to a replica that died before running it, or one re-queued by a recovery,
        is in no pool's memory; an idle pool takes it from the store. A cancel asked of another
        replica for a job running here arrives as a flag.
        """
        now = time.monotonic()
        if now - self._scanned < SCAN_S:
            return
        self._scanned = now
        with self._lock:
            idle = sum(w.job_id is None for w in self._workers)
            known = {*self._queue, *(w.job_id for w in self._workers)}
        if idle:  # jobs queued elsewhere for a scan's time: their replica is busy or gone
            waiting = [i for i in self.store.queued_job_ids(time.time() - SCAN_S) if i not in known]
            with self._lock:
                self._queue.extend(waiting)
        if idle == len(self._workers):
            return
        requested = set(self.store.cancel_requests())
        with self._lock:
            for worker in self._workers:
                if worker.job_id in requested and worker.stop_requested is None:
                    worker.cancel.set()
                    worker.stop_requested, worker.stop_reason = time.monotonic(), "cancelled"

    def _lost(self, worker: _Worker, reason: str) -> None:
        """Queue again the job of a worker that died mid-job (once), else fail it (``reason``)."""
        job_id, attempts = worker.job_id, worker.attempts
        assert job_id is not None
        worker.job_id = None
        if attempts < MAX_ATTEMPTS and self._stored(
            "release job", lambda: self.store.release_job(job_id)
        ):
            log.warning("job queued again: its worker died", extra={"job_id": job_id})
            self.on_change(job_id, "queued")
            with self._lock:
                self._queue.appendleft(job_id)
            return
        self._finish(
            job_id, "failed", error=f"{reason} (attempt {attempts} of {MAX_ATTEMPTS}; not retried)"
        )

    def _receive(self, worker: _Worker) -> None:
        kind, job_id, payload = worker.conn.recv()
        if job_id != worker.job_id:
            return
        if kind == "lost":
            self._lost(worker, str(payload))
            return
        if kind == "progress":
            self._stored("progress", lambda: self.store.update_job(job_id, progress=payload))
            return
        if kind == "solver_output":
            if payload:
                self._stored(
                    "solver output", lambda: self.store.update_job(job_id, solver_output=payload)
                )
            return
        self._recent_s.append(time.monotonic() - worker.started)
        if kind == "succeeded" and not payload.get("succeeded", True):
            # A plan with a leg that did not converge is kept for inspection, but the job says
            # what its result says: it failed (and a mission is never made of it).
            failed = [
                f"leg {i + 1}: {leg.get('status')} ({leg.get('ipopt_status')})"
                for i, leg in enumerate(payload.get("legs", []))
                if leg.get("status") not in ("succeeded", "straight_line")
            ]
            self._finish(job_id, "failed", result=payload, error="; ".join(failed) or "failed")
        elif kind == "succeeded":
            self._finish(job_id, "succeeded", result=payload)
        else:
            if kind == "cancelled" and worker.stop_requested is not None:
                kind = worker.stop_reason  # the parent's own stop: a person's, or the clock's
                if kind == "timed_out":  # the worker heard a stop, the clock was the reason
                    payload = f"time limit of {worker.time_limit_s:.0f} s exceeded"
            self._finish(job_id, kind, error=str(payload))
        worker.job_id = None

    def _enforce(self, worker: _Worker) -> None:
        """Kill a worker that overran its limit or ignored a cancel past the grace period."""
        now = time.monotonic()
        if worker.job_id is None:
            return
        if worker.stop_requested is None and now - worker.started > worker.time_limit_s:
            worker.cancel.set()
            worker.stop_requested, worker.stop_reason = now, "timed_out"
        if worker.stop_requested is not None and now - worker.stop_requested > GRACE_S:
            job_id, cancelled = worker.job_id, worker.stop_reason == "cancelled"
            worker.process.terminate()
            worker.process.join(timeout=2.0)
            self._finish(
                job_id, "cancelled" if cancelled else "timed_out",
                error="cancelled (worker stopped)" if cancelled
                else f"time limit of {worker.time_limit_s:.0f} s exceeded (worker stopped)",
            )  # fmt: skip
            self._replace(worker)

    def _replace(self, worker: _Worker) -> None:
        fresh = self._spawn()
        with self._lock:
            self._workers[self._workers.index(worker)] = fresh

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._step()
            except STORE_ERRORS as exc:  # a store call not yet wrapped: back off, keep going
                self.store_error = f"loop: {type(exc).__name__}: {exc}"
                log.error("store failing in the pool loop: %s", exc)
                self._stop.wait(STORE_RETRY_MAX_S)

    def _step(self) -> None:
        """Dispatch, read what the workers sent, enforce limits: one turn of the loop."""
        self._scan()
        self._dispatch()
        conns = [w.conn for w in self._workers]
        try:
            ready = mpc.wait(conns, timeout=0.2)
        except OSError:
            ready = []
        for worker in list(self._workers):
            if worker.conn in ready:
                try:
                    self._receive(worker)
                except (EOFError, OSError):
                    if worker.job_id is not None:
                        self._lost(worker, "worker process died")
                    self._replace(worker)
                    continue
            elif not worker.process.is_alive():
                if worker.job_id is not None:
                    self._lost(worker, "worker process died")
                self._replace(worker)
                continue
            self._enforce(worker)
