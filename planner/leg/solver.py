"""IPOPT on a leg NLP: its options, a per-thread pool of solver instances, the typed result.

Solves of compiled NLPs run in worker processes where there are any
(:mod:`planner.leg.solver_processes`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca

from planner.arrays import FloatArray
from planner.leg.solver_processes import plain_outcome, solve_in_worker, solver_options
from planner.scenario import SolverOptions

#: IPOPT's statuses of a converged solve.
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass
class LegSolution:
    """Outcome of one IPOPT solve of a leg.

    Attributes
    ----------
    success
        IPOPT reported success (``Solve_Succeeded`` or ``Solved_To_Acceptable_Level``).
    ipopt_status
        IPOPT's return status string.
    iterations, solve_time_s, cost
        IPOPT iteration count, wall time of the solve, final objective.
    final_time_s
        T.
    coefficients_north, coefficients_east
        Flat-output coefficients.
    event_times_s
        Times (from the leg start) where the temporal periods begin: high-PND periods start at
        even indices, low-PND ones at odd indices (empty without temporal constraints).
    x, lam_g, lam_x
        Raw primal and dual solution (for warm starts).
    start_km, end_km
        The leg's ends as the NLP had them: ``x`` holds positions relative to ``start_km`` in
        units of the distance between them (:func:`planner.leg.guesses.rescaled`).
    limit_rounds, added_limit_tau
        Rounds of limit points added where the flown samples broke a limit, and where (tau)
        they sit (:mod:`planner.leg.refinement`).
    """

    success: bool
    ipopt_status: str
    iterations: int
    solve_time_s: float
    cost: float
    final_time_s: float
    coefficients_north: FloatArray
    coefficients_east: FloatArray
    event_times_s: FloatArray
    x: FloatArray = field(repr=False)
    lam_g: FloatArray = field(repr=False)
    lam_x: FloatArray = field(repr=False)
    start_km: tuple[float, float]
    end_km: tuple[float, float]
    limit_rounds: int = 0
    added_limit_tau: tuple[float, ...] = ()


def ipopt_options(solver: SolverOptions, warm: bool) -> dict[str, Any]:
    """IPOPT options of a solve; ``warm`` adds the warm-start ones."""
    warm_options: dict[str, Any] = (
        {
            "warm_start_init_point": "yes",
            # Measured on limit repairs (26: fig9's plan solved twice, 8, and 30 of its pop-up
            # re-plans, 18; the reversal's two): 1e-4 took 651 repair iterations against 1,057
            # cold, fewer in 25 of the 26;
            # 1e-6 took 385 there but 121 and 178 on the reversals against 85 and 23 cold
            # (its breaches are larger: a barrier that small leaves no room to move).
            "mu_init": 1e-4,
            "warm_start_bound_push": 1e-9,
            "warm_start_bound_frac": 1e-9,
            "warm_start_slack_bound_push": 1e-9,
            "warm_start_slack_bound_frac": 1e-9,
            "warm_start_mult_bound_push": 1e-9,
        }
        if warm
        else {}
    )
    return {
        "print_level": 0,
        "sb": "yes",
        "max_iter": solver.max_iterations,
        "max_wall_time": solver.max_wall_time_s,
        # Measured against 1e-6 (both with the limit repair and the zone-free start): fig9
        # 1,153 -> 911 iterations and 127.3 -> 126.6 expected detecting scans on its six legs;
        # fig8 403 -> 246; 30 seeded random missions (tests/test_random_scenarios.py) 12,813 ->
        # 11,821 iterations at 0.3 % lower reference cost. The bspline model (order 2 on one
        # axis of each table: its gradient jumps at the knots, and IPOPT can cycle there) fails
        # 9 of those 71 legs at either tolerance, so which fig9 legs it fails changes with tol.
        "tol": 1e-4,
        "acceptable_tol": 1e-3,
        # Measured on fig9's 16 starts (compiled functions): adaptive 1,075 iterations / 3.3 s,
        # monotone 947 / 2.2 s, monotone without MUMPS' scaling (these KKT systems are already
        # O(1)-scaled) 969 / 1.8 s, the same optima.
        "mu_strategy": "monotone",
        "mumps_permuting_scaling": 0,
        "mumps_scaling": 0,
        **warm_options,
        **solver.ipopt,
    }


class SolverPool:
    """IPOPT instances of one NLP, lent to one thread at a time.

    One instance must not run in two threads at once (IPOPT's memory is per instance), so
    :meth:`checkout` lends a free one or builds another. Instances are kept per option set.

    Parameters
    ----------
    nlp
        The NLP's MX expressions (the virtual machine evaluates them when ``library`` is None).
    library
        A compiled library of the NLP's functions (:mod:`planner.leg.compiled`), or None.
    expand
        Evaluate in SX rather than MX in the virtual machine (several times faster; impossible
        for models with MX-only nodes).
    """

    def __init__(self, nlp: dict[str, Any], library: Path | None, expand: bool) -> None:
        self._nlp, self.library, self._expand = nlp, library, expand
        self._free: dict[tuple[tuple[str, Any], ...], list[ca.Function]] = {}
        self._lock = threading.Lock()
        self._build_lock = threading.Lock()

    def _new_solver(self, options: dict[str, Any]) -> ca.Function:
        common = solver_options(options)
        if self.library is not None:
            return ca.nlpsol("leg", "ipopt", str(self.library), common)
        return ca.nlpsol("leg", "ipopt", self._nlp, {**common, "expand": self._expand})

    @contextmanager
    def checkout(self, options: dict[str, Any]) -> Iterator[ca.Function]:
        """Lend a solver instance that no other thread is using (building one if none is free)."""
        key = tuple(sorted(options.items()))
        with self._lock:
            free = self._free.setdefault(key, [])
            nlpsol = free.pop() if free else None
        if nlpsol is None:
            # Building from the shared MX graph is not thread-safe (seen: segfaults); solving is.
            with self._build_lock:
                nlpsol = self._new_solver(options)
        try:
            yield nlpsol
        finally:
            with self._lock:
                self._free[key].append(nlpsol)

    def solve(
        self, options: dict[str, Any], args: dict[str, Any]
    ) -> tuple[dict[str, Any], dict[str, Any], float]:
        """Run one solve; return IPOPT's outputs, its stats and the wall time.

        A compiled NLP is solved in a worker process where there are workers
        (:mod:`planner.leg.solver_processes`), else in this thread.
        """
        if self.library is not None:
            outcome = solve_in_worker(str(self.library), options, args)
            if outcome is not None:
                return outcome
        with self.checkout(options) as nlpsol:
            t0 = time.perf_counter()
            out = nlpsol(**args)
            elapsed = time.perf_counter() - t0
            return plain_outcome(out, nlpsol.stats(), elapsed)
