"""Worker-process solves: the same as in the caller's thread, a dead worker survived."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from planner.leg import solver_processes
from planner.leg.compiled import compiler
from planner.leg.problem import LegProblem, LegShape
from planner.leg.solver import LegSolution
from planner.leg.transcription import LegTranscription, transcription_for
from planner.mission import leg_boundary
from planner.scenario import load_scenario

needs_compiler = pytest.mark.skipif(compiler() is None, reason="no C compiler (cc) on this machine")


def _fig7_leg() -> tuple[LegTranscription, LegProblem]:
    """fig7's leg with its three radars (its compiled shape is the suite's cached one)."""
    scenario = load_scenario("fig7")
    solver = scenario.solver
    shape = LegShape.of(len(scenario.radars), solver, scenario.guidance, scenario.objective)
    problem = LegProblem(
        leg_boundary(scenario, 0, None), scenario.vehicle, scenario.radars, scenario.objective,
        solver,
    )  # fmt: skip
    return transcription_for(shape), problem


def _solve(tr: LegTranscription, problem: LegProblem, offset_km: float) -> LegSolution:
    return tr.solve(problem, tr.guess(problem.boundary, offset_km))


@needs_compiler
def test_a_solve_in_a_worker_is_the_same_solve_as_in_the_callers_thread() -> None:
    tr, problem = _fig7_leg()
    assert tr.library is not None, tr.compiled.status
    here = [_solve(tr, problem, offset) for offset in (-20.0, 0.0, 20.0)]
    with solver_processes.solver_workers(2) as count:
        assert count == 2
        pids = solver_processes.worker_pids()
        there = [_solve(tr, problem, offset) for offset in (-20.0, 0.0, 20.0)]
        assert solver_processes.worker_pids() and os.getpid() not in pids
    assert solver_processes.worker_pids() == []  # stopped with the block that started them
    for a, b in zip(here, there, strict=True):
        # The same library, options and inputs, so the same arithmetic: equal to the last bit
        # is expected; 1e-12 allows for nothing but a different summation order.
        assert (a.ipopt_status, a.iterations) == (b.ipopt_status, b.iterations)
        assert a.cost == pytest.approx(b.cost, rel=1e-12)
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.lam_g, b.lam_g, rtol=0, atol=1e-9)
        assert b.solve_time_s > 0


@needs_compiler
def test_a_worker_killed_mid_solve_leaves_that_solve_to_the_callers_thread() -> None:
    tr, problem = _fig7_leg()
    reference = _solve(tr, problem, 0.0)
    with solver_processes.solver_workers(1):
        _solve(tr, problem, 0.0)  # the worker has started and built this solver
        (pid,) = solver_processes.worker_pids()

        def kill_soon() -> None:
            time.sleep(0.02)
            os.kill(pid, signal.SIGKILL)

        killer = threading.Thread(target=kill_soon)
        killer.start()
        solutions = [_solve(tr, problem, 0.0) for _ in range(20)]  # one of them meets the kill
        killer.join()
        # The pool that lost its worker is dropped: what follows runs here.
        assert solver_processes.worker_pids() == []
    for solution in solutions:
        assert (solution.ipopt_status, solution.iterations) == (
            reference.ipopt_status,
            reference.iterations,
        )
        np.testing.assert_allclose(solution.x, reference.x, rtol=0, atol=1e-12)


def test_no_workers_run_unless_started() -> None:
    # Started on import or by a first solve, a worker would import the caller's main script,
    # and plan again in every worker where it plans at its top level.
    assert solver_processes.worker_pids() == []
    with solver_processes.solver_workers(0) as count:
        assert count == 0 and solver_processes.worker_pids() == []


def test_workers_end_when_the_process_that_started_them_is_killed() -> None:
    # A service killed with SIGKILL: its workers must not wait for ever on their task queue.
    script = (
        "import time\n"
        "from planner.leg import solver_processes as sp\n"
        "sp.start_workers(2)\n"
        "while not sp.workers_ready(): time.sleep(0.05)\n"
        "print(' '.join(map(str, sp.worker_pids())), flush=True)\n"
        "time.sleep(600)\n"
    )
    with subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True) as p:
        assert p.stdout is not None
        workers = [int(pid) for pid in p.stdout.readline().split()]
        assert len(workers) == 2 and all(_alive(pid) for pid in workers)
        pids = [*workers, _parent(workers[0])]  # and the fork server they were forked from
        assert pids[-1] != p.pid
        p.kill()
        p.wait(timeout=10)
    deadline = time.monotonic() + 10.0
    while any(_alive(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in pids)


def _parent(pid: int) -> int:
    """The parent process id of ``pid``."""
    with open(f"/proc/{pid}/stat") as stat:
        return int(stat.read().rsplit(")", 1)[1].split()[1])


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, dead but not yet reaped by its parent, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
