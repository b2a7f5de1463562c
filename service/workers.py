"""What runs a planning job: the job's body, and the local worker process that runs job after job.

:func:`plan_job` is the same wherever a job runs (a local worker process here, a Ray actor in
:mod:`service.ray_workers`): it plans, sends its progress, stops at a cancel or its deadline at
each multi-start, and sends the solver's output and the outcome, as messages
``(kind, job id, payload)`` that :class:`service.jobs.PlanningPool` reads.
"""

from __future__ import annotations

import multiprocessing.connection as mpc
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

#: One message of a worker to the pool: (kind, job id, payload). Kinds: progress, solver_output,
#: then one of succeeded, failed, cancelled, timed_out; or lost (the worker died mid-job).
Message = tuple[str, str, Any]
#: One job for a worker: (job id, scenario document, time limit s).
Task = tuple[str, dict[str, Any], float]


class _StopError(Exception):
    """Raised inside a worker to abandon its job (cancelled or out of time)."""


#: How much of a job's solver output is kept with the job (its end: where IPOPT says why).
SOLVER_OUTPUT_BYTES = 64 * 1024


@contextmanager
def _solver_output(sink: list[str]) -> Iterator[None]:
    """Send what the process writes to file descriptors 1 and 2 into a file; keep its tail.

    IPOPT prints through C stdio, beneath Python: with ``print_level`` 12 one fig7 job wrote
    77 MiB into the service's log. Here the worker's descriptors point at a temporary file for
    the job, C's buffers are flushed before they are put back, and the last
    :data:`SOLVER_OUTPUT_BYTES` go with the job's result.
    """
    import ctypes
    import sys
    import tempfile

    libc = ctypes.CDLL(None)
    with tempfile.TemporaryFile() as file:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = [os.dup(1), os.dup(2)]
        os.dup2(file.fileno(), 1)
        os.dup2(file.fileno(), 2)
        try:
            yield
        finally:
            libc.fflush(None)
            sys.stdout.flush()
            sys.stderr.flush()
            for fd, copy in zip((1, 2), saved, strict=True):
                os.dup2(copy, fd)
                os.close(copy)
            size = file.seek(0, os.SEEK_END)
            file.seek(max(0, size - SOLVER_OUTPUT_BYTES))
            tail = file.read().decode("utf-8", "replace")
            sink.append(tail if size <= SOLVER_OUTPUT_BYTES else f"[{size} bytes, the last "
                        f"{SOLVER_OUTPUT_BYTES}]\n{tail}")  # fmt: skip


@contextmanager
def quiet_solver() -> Iterator[None]:
    """Run the block with the process's descriptors 1 and 2 taken away, their output dropped."""
    with _solver_output([]):
        yield


def plan_job(task: Task, cancelled: Callable[[], bool], send: Callable[[Message], None]) -> None:
    """Plan one job, sending its progress, its solver output and its outcome.

    Parameters
    ----------
    task
        The job: its id, its scenario document and its time limit.
    cancelled
        Asked at each multi-start: True stops the job as cancelled.
    send
        Where the messages go, in order.
    """
    from planner.mission import PlanProgress, plan_mission
    from planner.scenario import Scenario

    job_id, document, time_limit_s = task
    deadline = time.monotonic() + time_limit_s

    def progress(p: PlanProgress) -> None:
        send(("progress", job_id, {
            "legs_done": p.legs_done, "legs": p.legs,
            "leg": p.leg + 1, "starts_done": p.starts_done, "starts": p.starts,
        }))  # fmt: skip
        # The deadline first: the pool also asks for a stop when the time is up.
        if time.monotonic() > deadline:
            raise _StopError(f"time limit of {time_limit_s:.0f} s exceeded")
        if cancelled():
            raise _StopError("cancelled")

    output: list[str] = []
    outcome: Message
    try:
        scenario = Scenario.model_validate(document)
        with _solver_output(output):
            outcome = ("succeeded", job_id, plan_mission(scenario, progress).to_json())
    except _StopError as stop:
        outcome = ("cancelled" if str(stop) == "cancelled" else "timed_out", job_id, str(stop))
    except Exception as exc:  # reported as the job's error, the worker lives on
        outcome = ("failed", job_id, f"{type(exc).__name__}: {exc}")
    send(("solver_output", job_id, output[0] if output else ""))
    send(outcome)


def local_worker_main(conn: mpc.Connection, cancel: Any) -> None:
    """Worker process: plan each job received on ``conn`` and report back on it."""
    while True:
        task = conn.recv()
        if task is None:
            return
        # The parent cleared ``cancel`` before sending.
        plan_job(task, cancel.is_set, conn.send)
