"""Planning workers on a Ray cluster (``LOWOBS_EXECUTOR=ray``, the cluster at ``RAY_ADDRESS``).

Each worker is a long-lived actor (one CPU) that runs :func:`service.workers.plan_job` job after
job and so keeps its compiled NLPs warm. In this process a thread per actor stands where a local
worker process would: it takes the pool's tasks from a pipe, runs them on the actor, forwards
the actor's messages back (progress every :data:`POLL_S`) and passes a cancel on. The pool
therefore treats a Ray worker as it treats a local one. An actor that dies (its process killed,
its node gone) is reported as ``lost``: the pool queues its job again once, then fails it.
"""

from __future__ import annotations

import logging
import multiprocessing.connection as mpc
import os
import signal
import threading
from collections import deque
from typing import Any

from service.workers import Message, Task, plan_job

log = logging.getLogger("lowobs.ray")
#: How often a busy worker's messages are fetched from its actor, and an idle actor is pinged (s).
POLL_S = 0.25
#: An idle actor that does not answer a ping in this long is taken for dead (s).
PING_TIMEOUT_S = 10.0


class PlannerActor:
    """The actor: plans one job at a time; its messages are drained by the service's thread."""

    def __init__(self) -> None:
        self._messages: deque[Message] = deque()
        self._cancelled: set[str] = set()

    def pid(self) -> int:
        """Return the actor's process id (the tests kill it)."""
        return os.getpid()

    def plan(self, task: Task) -> list[Message]:
        """Plan ``task``; return the messages not yet drained (its outcome last)."""
        job_id = task[0]
        plan_job(task, lambda: job_id in self._cancelled, self._messages.append)
        self._cancelled.discard(job_id)
        return self.drain()

    def drain(self) -> list[Message]:
        """Return and forget the messages sent so far."""
        out = []
        while self._messages:
            out.append(self._messages.popleft())
        return out

    def cancel(self, job_id: str) -> None:
        """Stop ``job_id`` at its next multi-start (kept per job: it may not have begun yet)."""
        self._cancelled.add(job_id)


def connect() -> None:
    """Join the Ray cluster at ``RAY_ADDRESS`` (a local one of this process without it)."""
    import ray

    if not ray.is_initialized():
        # ray.init takes SIGTERM for itself (a bare exit): the server's own graceful stop is
        # put back, so a stopped replica still leaves its jobs for the others.
        handler = signal.getsignal(signal.SIGTERM)
        ray.init(
            address=os.environ.get("RAY_ADDRESS"), namespace="lowobs", log_to_driver=False,
            configure_logging=False,
        )  # fmt: skip
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, handler)


class _ActorProcess:
    """What the pool asks of a worker's process, for an actor and its thread."""

    def __init__(self, worker: RayWorker) -> None:
        self._worker = worker

    def is_alive(self) -> bool:
        return self._worker.alive

    def terminate(self) -> None:
        self._worker.kill()

    def join(self, timeout: float | None = None) -> None:
        self._worker.thread.join(timeout)


class RayWorker:
    """One actor and the thread that runs the pool's tasks on it.

    ``process``, ``conn`` and ``cancel`` are what the pool holds of any worker: something alive
    or not, the pool's end of a pipe, and a flag the pool sets to stop the job.
    """

    def __init__(self) -> None:
        import ray

        connect()
        self._ray = ray
        remote: Any = ray.remote  # its stubs know no actor options
        self.actor = remote(num_cpus=1, max_concurrency=4)(PlannerActor).remote()
        self.conn, self._conn = mpc.Pipe()
        self.cancel = threading.Event()
        self.process = _ActorProcess(self)
        self.alive = True
        self.thread = threading.Thread(target=self._run, name="ray-worker", daemon=True)
        self.thread.start()

    def kill(self) -> None:
        """End the actor (the pool's last word to a worker that ignored a stop)."""
        self.alive = False
        try:
            self._ray.kill(self.actor, no_restart=True)
        except Exception as exc:  # already gone
            log.info("ray worker already gone: %s", exc)

    def _run(self) -> None:
        try:
            while self.alive:
                if not self._conn.poll(POLL_S * 8):
                    self._ping()
                    continue
                task = self._conn.recv()
                if task is None:
                    break
                self._run_task(task)
        except (EOFError, OSError):  # the pool is gone
            pass
        finally:
            self.alive = False

    def _ping(self) -> None:
        try:
            self._ray.get(self.actor.pid.remote(), timeout=PING_TIMEOUT_S)
        except Exception as exc:  # dead or unreachable: the pool replaces this worker
            log.warning("ray worker did not answer a ping: %s", exc)
            self.alive = False

    def _run_task(self, task: Task) -> None:
        ray = self._ray
        job_id = task[0]
        done = self.actor.plan.remote(task)
        told = False
        try:
            while True:
                ready, _ = ray.wait([done], timeout=POLL_S)
                if ready:
                    self._forward(ray.get(done))
                    return
                if self.cancel.is_set() and not told:
                    self.actor.cancel.remote(job_id)
                    told = True
                self._forward(ray.get(self.actor.drain.remote()))
        except ray.exceptions.RayError as exc:
            log.warning("ray worker lost mid-job", extra={"job_id": job_id})
            self.alive = False
            self._conn.send(("lost", job_id, f"ray worker lost: {type(exc).__name__}"))

    def _forward(self, messages: list[Message]) -> None:
        for message in messages:
            self._conn.send(message)
