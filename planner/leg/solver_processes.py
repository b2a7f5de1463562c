"""IPOPT solves of compiled NLPs in worker processes, off the calling process's interpreter lock.

CasADi takes Python's interpreter lock back during a solve, so a solve in a thread slows
whenever other Python threads of its process run: measured on this machine with four fig9
solves (1.2 s), a thread holding the lock half the time made them 1.7x slower in the caller's
thread and 1.0-1.1x in a worker process. A live mission solves beside its telemetry listener
and the service's event loop: bench_live's update -> verified went from p50 1.92 s, p95 3.22 s
(solves in threads) to 1.38 s, 2.15 s (in workers), 10 flights each in one hour. A plan alone
gains nothing (fig9 in 4.07-4.21 s against 3.98-4.19 s in threads, medians of 4 runs).

The service and ``lowobs fly`` start the workers (:func:`start_workers`); a library caller may
too. They are not started on import or on a first solve: a worker process imports the caller's
main script (multiprocessing does), and a script that plans at its top level, without an
``if __name__ == "__main__":`` guard, would plan again in every worker. A worker keeps the
solvers it built (by library and options) for the next solve. Only solves of a compiled
library go to a worker: the virtual machine's NLP is a graph in the caller's memory. Workers
start from a fork server (never a fork of a process with threads); a pool whose worker died
is dropped, and that solve and those after it run in the caller's thread.
"""

from __future__ import annotations

import logging
import multiprocessing
import multiprocessing.connection
import os
import threading
import time
from collections import OrderedDict
from collections.abc import Iterator
from concurrent.futures import CancelledError, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from typing import Any

import casadi as ca

from planner.arrays import vector
from planner.settings import PlannerSettings

log = logging.getLogger(__name__)

#: Solvers a worker keeps, the least recently used dropped first (fig9's plan solved in 7
#: libraries, each with cold and warm options; a live mission's pop-up shapes add a few).
KEPT_SOLVERS = 32

_pool: ProcessPoolExecutor | None = None
_started: list[Future[bool]] = []  # one per worker: done once it answered
_pool_lock = threading.Lock()
_solvers: OrderedDict[tuple[str, tuple[tuple[str, Any], ...]], ca.Function] = OrderedDict()

#: What a solve returns: IPOPT's outputs (arrays; the cost a float), its stats, the wall time.
SolveOutcome = tuple[dict[str, Any], dict[str, Any], float]


def solver_options(ipopt: dict[str, Any]) -> dict[str, Any]:
    """Return the ``nlpsol`` options of a leg solve with IPOPT options ``ipopt``."""
    return {
        "ipopt": ipopt,
        "print_time": False,
        # Multipliers of the parameters are never used (and their NaN at zero-speed points
        # only printed warnings); IPOPT itself cuts a step that meets a NaN.
        "calc_lam_p": False,
        "show_eval_warnings": False,
    }


def plain_outcome(out: dict[str, Any], stats: dict[str, Any], elapsed: float) -> SolveOutcome:
    """Return a solve's outputs as plain arrays and its stats without the per-iteration log."""
    arrays = {k: float(v) if k == "f" else vector(v) for k, v in out.items()}
    return arrays, {k: v for k, v in stats.items() if k != "iterations"}, elapsed


def _solve_here(library: str, ipopt: dict[str, Any], args: dict[str, Any]) -> SolveOutcome:
    """Solve in this (worker) process, with a solver kept from an earlier solve if there is one."""
    key = (library, tuple(sorted(ipopt.items())))
    nlpsol = _solvers.pop(key, None)
    if nlpsol is None:
        nlpsol = ca.nlpsol("leg", "ipopt", library, solver_options(ipopt))
    _solvers[key] = nlpsol
    while len(_solvers) > KEPT_SOLVERS:
        _solvers.popitem(last=False)
    t0 = time.perf_counter()
    out = nlpsol(**args)
    elapsed = time.perf_counter() - t0
    return plain_outcome(out, nlpsol.stats(), elapsed)


def _exit_with_parent() -> None:
    """End this worker when the process that started it dies (each worker's initializer).

    An orphaned worker would wait for ever: it holds both ends of its task queue, so the
    queue never reads as closed (seen: a service killed with SIGKILL left its two workers
    behind). The parent's sentinel, a pipe it holds open, reads as closed once it is gone.
    """
    parent = multiprocessing.parent_process()
    if parent is None or parent.sentinel is None:
        return
    sentinel = parent.sentinel

    def watch() -> None:
        multiprocessing.connection.wait([sentinel])
        os._exit(0)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _ready() -> bool:
    """Nothing: a worker that answers has started (and imported CasADi)."""
    return True


def start_workers(count: int | None = None) -> bool:
    """Start ``count`` solver workers (None: ``LOWOBS_SOLVER_PROCESSES``); True if it did now.

    Does nothing where workers run already, or for 0 (every solve stays in its caller's
    thread). The workers are started in the background: the first solve does not wait for the
    fork server's imports (about a second here).
    """
    global _pool
    size = PlannerSettings().solver_processes if count is None else count
    with _pool_lock:
        if _pool is not None or size <= 0:
            return False
        context = multiprocessing.get_context("forkserver")
        # The server imports this module (and CasADi) once; every worker forks from it.
        context.set_forkserver_preload([__name__])
        _pool = ProcessPoolExecutor(size, mp_context=context, initializer=_exit_with_parent)
        _started[:] = [_pool.submit(_ready) for _ in range(size)]
        return True


def workers_ready() -> bool:
    """Return True once every worker started has answered (True where none was started).

    A live mission's rehearsal waits for this: on a fresh fork server it takes 1-2 s, and a
    rehearsal timed beside it measured 3.95 s against 1.66 s (bench_live, medians of 10).
    """
    return all(f.done() for f in _started)


@contextmanager
def solver_workers(count: int | None = None) -> Iterator[int]:
    """Run the block with solver workers (:func:`start_workers`); yield how many there are.

    Stops them at the end only where this started them (a service that runs them already
    keeps them).
    """
    started = start_workers(count)
    try:
        yield len(_started)
    finally:
        if started:
            stop_workers()


def _replace_broken(broken: ProcessPoolExecutor) -> None:
    """Drop ``broken`` (a worker died): solves run in their callers' threads from now on."""
    global _pool
    with _pool_lock:
        if _pool is broken:
            _pool = None
            _started.clear()
    broken.shutdown(wait=False, cancel_futures=True)


def solve_in_worker(
    library: str, ipopt: dict[str, Any], args: dict[str, Any]
) -> SolveOutcome | None:
    """Solve the compiled NLP ``library`` in a worker process; None: solve it in this thread.

    None where no workers run (:func:`start_workers`) or the pool broke during this solve (a
    worker died; logged, and the pool dropped).
    """
    pool = _pool
    if pool is None:
        return None
    plain = {k: vector(v) for k, v in args.items()}
    try:
        return pool.submit(_solve_here, library, ipopt, plain).result()
    except BrokenProcessPool as exc:  # at the submit (found broken) or while it ran
        log.warning("a solver worker died (%s); this solve runs in the caller's thread", exc)
        _replace_broken(pool)
        return None
    except CancelledError:  # stopped while this solve was queued
        return None
    except RuntimeError:
        if pool is _pool:
            raise  # the solve's own error, raised in the worker
        return None  # stopped since it was read: the executor refused the submit


def worker_pids() -> list[int]:
    """Return the process ids of the running solver workers (empty where none run)."""
    pool = _pool
    if pool is None:
        return []
    processes = getattr(pool, "_processes", None) or {}  # the executor's own map, pid -> process
    return sorted(processes)


def stop_workers() -> None:
    """Stop the workers: solves run in their callers' threads until they are started again."""
    global _pool
    with _pool_lock:
        pool, _pool = _pool, None
        _started.clear()
    if pool is not None:
        pool.shutdown(wait=True, cancel_futures=True)
