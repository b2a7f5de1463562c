"""The leg transcription: one shape's NLP, compiled once, solved for any leg of that shape.

Build once (``LegTranscription(shape)``: the graph in 0.01 s, its functions compiled to C in
4-6 s the first time a shape is met and loaded from the cache after that, see
:mod:`planner.leg.compiled`; ``bench/bench_legs.py`` prints these), then call
:meth:`LegTranscription.solve` with each leg's :class:`LegProblem`.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from typing import Any

import numpy as np

from planner.arrays import FloatArray, vector
from planner.flat_basis import FlatBasis
from planner.guidance import load_guidance
from planner.leg import guesses
from planner.leg.bounds import Bounds, leg_bounds
from planner.leg.compiled import compile_nlp, compile_nlps
from planner.leg.nlp import build_leg_nlp
from planner.leg.problem import LegBoundary, LegProblem, LegShape
from planner.leg.solver import CONVERGED, LegSolution, SolverPool, ipopt_options
from planner.scenario import Scenario, SolverOptions
from planner.settings import PlannerSettings
from planner.trajectory import LegTrajectory

log = logging.getLogger(__name__)


class LegTranscription:
    """The compiled NLP of one leg shape, with its solver pool and initial guesses."""

    def __init__(self, shape: LegShape) -> None:
        t0 = time.perf_counter()
        self.shape = shape
        self.leg_nlp = build_leg_nlp(shape)
        self.nlp = self.leg_nlp.nlp
        self.graph_time_s = time.perf_counter() - t0
        #: The NLP's functions as a compiled library (None: CasADi's virtual machine evaluates
        #: them); compiled once per machine and shape, see planner.leg.compiled.
        self.compiled = compile_nlp(self.nlp, shape.identifier)
        self.library = self.compiled.library
        # In the virtual machine SX runs several times faster than MX; the B-spline node exists
        # only in MX.
        self._pool = SolverPool(
            self.nlp, self.library, expand=not load_guidance(shape.guidance).needs_mx
        )

    @property
    def basis(self) -> FlatBasis:
        """The flat outputs' B-spline basis."""
        return self.leg_nlp.basis

    @property
    def n_x(self) -> int:
        """Number of unknowns."""
        return self.leg_nlp.n_x

    @property
    def n_g(self) -> int:
        """Number of constraint rows."""
        return self.leg_nlp.n_g

    @property
    def evaluation(self) -> str:
        """How the NLP's functions are evaluated: ``compiled`` or ``virtual machine``."""
        return "compiled" if self.library is not None else "virtual machine"

    def parameters(self, problem: LegProblem) -> FloatArray:
        """Return the parameter vector of a leg."""
        return self.leg_nlp.parameters.pack(
            problem, self.leg_nlp.added_basis(problem.added_limit_tau)
        )

    def bounds(self, problem: LegProblem) -> Bounds:
        """Return ``lbx, ubx, lbg, ubg`` of a leg."""
        return leg_bounds(self.leg_nlp, problem)

    def solver(self, solver: SolverOptions, warm: bool = False) -> Any:
        """Return an IPOPT solver for these options (built once per option set).

        ``warm`` starts from the given primal-dual point with a small barrier parameter, so a
        re-solve near a previous solution takes a few iterations instead of re-entering the
        interior from scratch.
        """
        with self._pool.checkout(ipopt_options(solver, warm)) as nlpsol:
            return nlpsol

    def solve(
        self, problem: LegProblem, x0: FloatArray, warm: LegSolution | None = None
    ) -> LegSolution:
        """Solve one leg from the initial guess ``x0`` (or warm-started from ``warm``)."""
        lbx, ubx, lbg, ubg = self.bounds(problem)
        args: dict[str, Any] = {
            "x0": warm.x if warm is not None else x0,
            "p": self.parameters(problem),
            "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg,
        }  # fmt: skip
        if warm is not None:
            args["lam_g0"], args["lam_x0"] = warm.lam_g, warm.lam_x
        out, stats, elapsed = self._pool.solve(
            ipopt_options(problem.solver, warm is not None), args
        )
        return self._solution(problem, out, stats, elapsed)

    def _solution(
        self, problem: LegProblem, out: Any, stats: dict[str, Any], elapsed: float
    ) -> LegSolution:
        """Unscale IPOPT's outputs into a :class:`LegSolution`."""
        x = vector(out["x"])
        layout, boundary = self.leg_nlp.variables, problem.boundary
        length, t_ref = boundary.length_km, boundary.length_km / problem.vehicle.speed_max_km_s
        status = str(stats.get("return_status", "unknown"))
        final_time = float(x[layout.theta]) * t_ref
        return LegSolution(
            success=status in CONVERGED,
            ipopt_status=status,
            iterations=int(stats.get("iter_count", -1)),
            solve_time_s=elapsed,
            cost=float(out["f"]) * t_ref,
            final_time_s=final_time,
            coefficients_north=boundary.start_km[0] + length * x[layout.north],
            coefficients_east=boundary.start_km[1] + length * x[layout.east],
            event_times_s=np.cumsum(np.concatenate([[0.0], x[layout.events][:-1]])) * final_time
            if layout.temporal_events
            else np.zeros(0),
            x=x,
            lam_g=vector(out["lam_g"]),
            lam_x=vector(out["lam_x"]),
            start_km=boundary.start_km,
            end_km=boundary.end_km,
        )

    def trajectory(self, solution: LegSolution, start_time_s: float) -> LegTrajectory:
        """Return the solved leg as a function of mission time."""
        coefficients = np.column_stack([solution.coefficients_north, solution.coefficients_east])
        return LegTrajectory(
            self.basis.knots, self.basis.order, coefficients, solution.final_time_s, start_time_s
        )

    # -- initial guesses ---------------------------------------------------------------------
    def guess(self, boundary: LegBoundary, lateral_offset_km: float = 0.0) -> FloatArray:
        """Return the straight leg at top speed, bowed by ``lateral_offset_km``."""
        return guesses.bowed_guess(self.leg_nlp, boundary, lateral_offset_km)


_TRANSCRIPTIONS: dict[LegShape, LegTranscription] = {}
_TRANSCRIPTIONS_LOCK = threading.Lock()


def clear_transcriptions() -> None:
    """Drop every cached transcription; the next use builds afresh (``LOWOBS_NLP_COMPILE``)."""
    with _TRANSCRIPTIONS_LOCK:
        _TRANSCRIPTIONS.clear()


def transcription_for(shape: LegShape) -> LegTranscription:
    """Return the cached transcription of ``shape`` (built on first use).

    One built while its library compiled in the background (in the virtual machine) is built
    again once the library is there.
    """
    with _TRANSCRIPTIONS_LOCK:
        cached = _TRANSCRIPTIONS.get(shape)
        pending = cached.compiled.pending if cached is not None else None
        if cached is None or (pending is not None and pending.exists()):
            cached = _TRANSCRIPTIONS[shape] = LegTranscription(shape)
        return cached


def shapes_of(scenario: Scenario, radars: int) -> list[LegShape]:
    """Return every shape a leg of ``scenario`` modelling ``radars`` radars may be solved in.

    Its own; without temporal events where it has them (the relaxed first solve of each start);
    and each of those with the limit-repair points added (:mod:`planner.leg.refinement`).
    """
    solver = scenario.solver
    shape = LegShape.of(radars, solver, scenario.guidance, scenario.objective, scenario.temporal)
    shapes = [shape]
    if shape.temporal_events:
        shapes.append(dataclasses.replace(shape, temporal_events=0))
    if solver.added_limit_points and solver.limit_rounds:
        shapes += [
            dataclasses.replace(s, added_limit_points=solver.added_limit_points) for s in shapes
        ]
    return shapes


def compile_shapes(
    shapes: list[LegShape], settings: PlannerSettings | None = None, jobs: int = 1
) -> list[str]:
    """Compile the libraries of ``shapes`` not yet cached, here and now; return each status.

    ``jobs`` compilers run at once (:func:`planner.leg.compiled.compile_nlps`).
    """
    nlps = [(build_leg_nlp(shape).nlp, shape.identifier) for shape in shapes]
    return [outcome.status for outcome in compile_nlps(nlps, settings, jobs)]


def popup_shapes(scenario: Scenario) -> list[LegShape]:
    """Return the shapes a re-plan after one pop-up radar may need (up to one radar more)."""
    return [s for r in range(1, len(scenario.radars) + 2) for s in shapes_of(scenario, r)]


_AHEAD: set[LegShape] = set()


def compile_ahead(shapes: list[LegShape]) -> threading.Thread | None:
    """Compile the libraries of ``shapes`` in a daemon thread, those not yet cached, and build them.

    What a live mission does at its start for one radar more than its plan has: a pop-up
    radar's first re-plan then finds its shapes compiled (on a cold cache, the first one
    compiled two, 7 s and 22 s, and missed its handover). Each shape once per process: the
    thread (None when every shape was seen before, as at each reconnect of a live mission).
    """
    with _TRANSCRIPTIONS_LOCK:
        todo = [s for s in dict.fromkeys(shapes) if s not in _AHEAD]
        _AHEAD.update(todo)
    if not todo:
        return None
    settings = PlannerSettings()  # the cache of now, not of whenever the thread gets there

    def run() -> None:
        for shape, status in zip(todo, compile_shapes(todo, settings), strict=True):
            log.info("%s: %s ahead of use", shape.identifier, status)
        # And built: a transcription takes 0.25-0.32 s to build from its cached library (a
        # four-radar shape, measured), which the first re-plan needing it would wait for.
        for shape in todo:
            transcription_for(shape)

    thread = threading.Thread(target=run, name="compile-ahead", daemon=True)
    thread.start()
    return thread
