"""Running a batch study's variants on an executor: local worker processes or a Ray cluster.

Each variant is planned by :func:`plan_variant` in a worker (a process of a local pool, or a
Ray task); a worker plans variant after variant, so its compiled NLPs stay warm. The runner
hands each finished variant's row to its caller as it comes, never all at the end, so a
caller can store it (a study resumed after a restart plans only what is missing) and show
progress. A worker that dies mid-variant has the variant planned again once (Ray's own task
retry; a rebuilt local pool), then the variant is a failed row naming why: never lost.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any, Literal

from planner.study import Variant, failed_row, study_row

log = logging.getLogger("lowobs.study")

#: What a worker sends back for a variant: its row, and its whole plan document if asked for.
Outcome = tuple[dict[str, Any], dict[str, Any] | None]


def _die_with_parent(parent_pid: int) -> None:
    """In a local worker: end it when the process that started it is gone.

    A pool's worker waits on a queue whose writing end it holds itself, so a parent that exits
    (a CLI run's end, a replica's SIGTERM or SIGKILL) left it waiting for ever: seen, 12 such
    processes after one test session.
    """

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def plan_variant(variant: Variant, keep_plan: bool) -> Outcome:
    """Plan one variant in a worker; return its row (and its plan when ``keep_plan``).

    The solver's own output is dropped (a study of 1,000 plans would print megabytes); a
    planning error is the variant's failed row, not the worker's end.
    """
    from planner.mission import plan_mission
    from service.workers import quiet_solver

    try:
        with quiet_solver():
            plan = plan_mission(variant.scenario).to_json()
    except Exception as exc:  # the variant failed, the worker goes on
        return failed_row(variant, f"{type(exc).__name__}: {exc}"), None
    return study_row(variant, plan), plan if keep_plan else None


@dataclass(frozen=True)
class _Run:
    """What one run calls back: each outcome, the cancel question, whose plan to keep."""

    on_outcome: Callable[[Variant, Outcome], None]
    cancelled: Callable[[], bool]
    keep_plan: Callable[[Variant], bool]


@dataclass
class StudyRunner:
    """Plans variants on ``executor`` with ``workers`` workers.

    Parameters
    ----------
    executor
        ``local``: a pool of spawned processes here; ``ray``: tasks of one CPU on the cluster at
        ``RAY_ADDRESS`` (:func:`service.ray_workers.connect`).
    workers
        Local processes, or Ray tasks in flight at once.
    """

    executor: Literal["local", "ray"] = "local"
    workers: int = 2
    _pool: ProcessPoolExecutor | None = field(default=None, init=False, repr=False)

    def _local_pool(self) -> ProcessPoolExecutor:
        """Return the local workers, kept from run to run (they keep their compiled NLPs)."""
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                self.workers, mp_context=mp.get_context("spawn"),
                initializer=_die_with_parent, initargs=(os.getpid(),),
            )  # fmt: skip
        return self._pool

    def close(self) -> None:
        """End the local workers (the next run starts new ones)."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def run(
        self,
        variants: Iterable[Variant],
        on_outcome: Callable[[Variant, Outcome], None],
        cancelled: Callable[[], bool] = lambda: False,
        keep_plan: Callable[[Variant], bool] = lambda v: v.index == 0,
    ) -> bool:
        """Plan every variant, calling ``on_outcome`` in this thread as each one ends.

        Returns False when ``cancelled`` stopped it first (the variants not yet ended are not
        planned; those running are abandoned).
        """
        todo = list(variants)
        if not todo:
            return True
        run = _Run(on_outcome, cancelled, keep_plan)
        return self._run_ray(todo, run) if self.executor == "ray" else self._run_local(todo, run)

    def _run_local(self, todo: list[Variant], run: _Run) -> bool:
        on_outcome, cancelled, keep_plan = run.on_outcome, run.cancelled, run.keep_plan
        tries = dict.fromkeys((v.index for v in todo), 0)
        while todo:
            pool = self._local_pool()
            pending: dict[Future[Outcome], Variant] = {}
            queue = list(todo)
            broken: list[Variant] = []
            try:
                while queue or pending:
                    # A few ahead per worker: enough to keep them busy, few to abandon on cancel.
                    while queue and len(pending) < 2 * self.workers:
                        variant = queue.pop(0)
                        tries[variant.index] += 1
                        pending[pool.submit(plan_variant, variant, keep_plan(variant))] = variant
                    done, _ = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                    if cancelled():
                        self.close()  # what runs is abandoned, what waits is dropped
                        return False
                    for future in done:
                        variant = pending.pop(future)
                        try:
                            outcome = future.result()
                        except BrokenProcessPool:
                            broken.append(variant)
                            continue
                        on_outcome(variant, outcome)
                    if broken:
                        self.close()
                        break
            except BaseException:
                self.close()
                raise
            # The pool broke (a worker died): what it held is planned again, once.
            again = [*broken, *pending.values(), *queue]
            for variant in again:
                if tries[variant.index] >= 2:
                    on_outcome(variant, (failed_row(variant, "worker process died twice"), None))
            todo = [v for v in again if tries[v.index] < 2]
            if todo:
                log.warning("study worker died; %d variants planned again", len(todo))
        return True

    def _run_ray(self, todo: list[Variant], run: _Run) -> bool:
        import ray

        on_outcome, cancelled, keep_plan = run.on_outcome, run.cancelled, run.keep_plan

        from service.ray_workers import connect

        connect()
        remote: Any = ray.remote  # its stubs know no task options
        # max_retries: a task whose worker or node dies is run again once, by Ray.
        task = remote(num_cpus=1, max_retries=1)(plan_variant)
        pending: dict[Any, Variant] = {}
        queue = list(todo)
        while queue or pending:
            # One task in flight per worker: Ray's scheduling latency is milliseconds, a plan's
            # a tenth of a second and more, and the count is then the parallelism asked for.
            while queue and len(pending) < self.workers:
                variant = queue.pop(0)
                pending[task.remote(variant, keep_plan(variant))] = variant
            done, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            if cancelled():
                for ref in pending:
                    ray.cancel(ref, force=True)
                return False
            for ref in done:
                variant = pending.pop(ref)
                try:
                    outcome = ray.get(ref)
                except ray.exceptions.RayError as exc:  # died twice, or cancelled by Ray
                    outcome = (failed_row(variant, f"ray task lost: {type(exc).__name__}"), None)
                on_outcome(variant, outcome)
        return True
