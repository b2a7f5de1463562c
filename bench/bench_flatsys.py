"""lowobs vs python-control's flatsys on a fixed-final-time fig7 leg (a script, not a test).

Both solve the same problem from the same start: the fig7 leg with the final time fixed to lowobs'
free-time optimum, the same initial and final position, the same B-spline space (10 intervals,
order 5, smoothness 4: 14 coefficients per output), the same 50 cost points, speed and turn-radius
limits at the same points, and the same integrand W_t + W_r sum_k -ln(1 - 0.99 PD_k) / scan_k with
the ann_log guidance and the smooth zone edge. flatsys runs scipy SLSQP with finite-difference
gradients; lowobs runs IPOPT with exact derivatives. Each result is scored by the reference
evaluator.

The common start is lowobs' bowed guess (flown at constant speed). flatsys' point_to_point takes no
initial guess (NotImplementedError in 0.10.2): it starts from the minimum-norm coefficients that
meet the endpoint conditions. So flatsys gets a basis of the *same* 14-dimensional spline space in
which one B-spline is replaced by the guess curve itself, scaled by 1e3: the guess meets the
endpoint conditions with coefficient 1e-3 there and 0 elsewhere, so the minimum-norm start is the
guess, up to flatsys' zero end accelerations (printed: within 10 m). The end velocities flatsys
needs are the guess's own; lowobs gets the same initial velocity and keeps its final heading bound.

Run: .venv/bin/python bench/bench_flatsys.py   (needs: pip install control)
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from typing import Any

import control.flatsys as fs
import numpy as np
from scipy.optimize import NonlinearConstraint

from planner.detection import PD_CAP
from planner.evaluation import evaluate_track
from planner.geometry import radar_geometry
from planner.guidance import load_guidance
from planner.leg.detection_cost import ZONE_EDGE_WIDTH_KM
from planner.leg.judging import reference_cost
from planner.leg.problem import LegProblem, LegShape
from planner.leg.starts import lateral_offsets
from planner.leg.transcription import LegTranscription
from planner.mission import leg_boundary
from planner.scenario import load_scenario
from planner.track import TrackSamples

GUESS_SCALE = 1e3
OURS_REPEATS = 7
THEIRS_REPEATS = 3


class GuessSpanBasis(fs.BasisFamily):  # type: ignore[misc]
    """A B-spline family with one function per output replaced by a fixed curve in its span."""

    def __init__(self, inner: Any, guess_coefficients: list[np.ndarray]) -> None:
        super().__init__(inner.N)
        self.inner = inner
        self.nvars = len(guess_coefficients)
        self.coef_offset = [inner.N * i for i in range(self.nvars)]
        self.coef_length = [inner.N] * self.nvars
        self.guess = guess_coefficients
        # Replace the B-spline the guess leans on most (the set still spans the same space).
        self.replaced = [1 + int(np.argmax(np.abs(c[1:-1]))) for c in guess_coefficients]

    def eval_deriv(self, i: int, k: int, t: Any, var: int | None = None) -> Any:
        """k-th derivative of basis function ``i`` of output ``var`` at ``t``."""
        var = 0 if var is None else var
        if i != self.replaced[var]:
            return self.inner.eval_deriv(i, k, t)
        coef = self.guess[var]
        return GUESS_SCALE * sum(c * self.inner.eval_deriv(j, k, t) for j, c in enumerate(coef))


def main() -> None:
    """Run both solvers and print the comparison."""
    scenario = load_scenario("fig7")
    solver = scenario.solver
    vehicle = scenario.vehicle
    shape = LegShape.of(len(scenario.radars), solver, scenario.guidance, scenario.objective)
    tr = LegTranscription(shape)
    p = tr.basis.n_coefficients
    boundary = leg_boundary(scenario, 0, None)
    offset = next(o for o in lateral_offsets(scenario, boundary) if o > 0)
    free = LegProblem(boundary, vehicle, scenario.radars, scenario.objective, solver)
    reference = tr.solve(free, tr.guess(boundary, offset))
    final_time = reference.final_time_s
    length = boundary.length_km
    theta = final_time / (length / vehicle.speed_max_km_s)

    # The common start: the bowed guess, flown in the fixed final time.
    guess = tr.guess(boundary, offset)
    guess[2 * p] = theta
    xi_n, xi_e = guess[:p], guess[p : 2 * p]
    cn = boundary.start_km[0] + length * xi_n
    ce = boundary.start_km[1] + length * xi_e
    d1 = tr.basis.matrix(np.array([0.0, 1.0]), 1) / final_time
    v0, vf = (float(d1[0] @ cn), float(d1[0] @ ce)), (float(d1[1] @ cn), float(d1[1] @ ce))

    # lowobs on the fixed-final-time problem: T pinned, final position exact (1 m), initial
    # velocity the guess's.
    fixed_solver = solver.model_copy(update={"final_radius_km": 0.001})
    fixed = dataclasses.replace(
        free,
        boundary=dataclasses.replace(boundary, initial_velocity_km_s=v0),
        solver=fixed_solver,
    )
    lbx, ubx, lbg, ubg = tr.bounds(fixed)
    lbx[2 * p] = ubx[2 * p] = theta
    nlpsol = tr.solver(fixed_solver)
    nlpsol(x0=guess, p=tr.parameters(fixed), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)  # warm-up
    ours_runs = []
    for _ in range(OURS_REPEATS):
        t0 = time.perf_counter()
        out = nlpsol(x0=guess, p=tr.parameters(fixed), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        ours_runs.append(time.perf_counter() - t0)
    ours_s = statistics.median(ours_runs)
    ours_status = str(nlpsol.stats()["return_status"])
    ours_iterations = int(nlpsol.stats()["iter_count"])
    x = np.asarray(out["x"]).ravel()
    ours = dataclasses.replace(
        reference,
        coefficients_north=boundary.start_km[0] + length * x[:p],
        coefficients_east=boundary.start_km[1] + length * x[p : 2 * p],
        final_time_s=final_time,
    )
    ours_samples = tr.trajectory(ours, 0.0).sample()

    # flatsys: flat outputs n, e; state (n, e, vn, ve), input (an, ae).
    def forward(state: np.ndarray, inp: np.ndarray, params: dict | None = None) -> list:
        return [np.array([state[0], state[2], inp[0]]), np.array([state[1], state[3], inp[1]])]

    def reverse(zflag: list, params: dict | None = None) -> tuple:
        n, e = zflag
        return np.array([n[0], e[0], n[1], e[1]]), np.array([n[2], e[2]])

    system = fs.FlatSystem(forward, reverse, inputs=2, outputs=4, states=4)
    model = load_guidance(scenario.guidance)
    weights = scenario.objective

    def integrand(state: np.ndarray, inp: np.ndarray) -> float:
        hazard = 0.0
        for radar in scenario.radars:
            geo = radar_geometry(
                state[0], state[1], vehicle.altitude_km, state[2], state[3],
                radar.north_km, radar.east_km, radar.up_km,
            )  # fmt: skip
            signature = model.signature(geo.elevation_rad, geo.azimuth_rad)
            pd = float(np.clip(model.pd(signature, geo.slant_range_km), 0, 1))
            inside = 0.5 * (
                1
                + np.tanh(
                    (radar.engagement_radius_km - geo.horizontal_range_km) / ZONE_EDGE_WIDTH_KM
                )
            )
            hazard += -np.log(1 - PD_CAP * pd * inside) / radar.scan_period_s
        return weights.time_weight + weights.risk_weight * hazard

    vmin, vmax = vehicle.speed_min_km_s, vehicle.speed_max_km_s
    radius = vehicle.min_turn_radius_km

    def limits(state: np.ndarray, inp: np.ndarray) -> np.ndarray:
        vn, ve, an, ae = state[2], state[3], inp[0], inp[1]
        speed_sq = vn**2 + ve**2
        return np.array([speed_sq, (vn * ae - ve * an) * radius / speed_sq**1.5])

    constraint = (NonlinearConstraint, limits, [vmin**2, -1.0], [vmax**2, 1.0])
    # flatsys' B-splines in time t (ours are in tau = t / T): the guess coefficients carry over
    # unchanged, since both are the same splines on the same breakpoints, scaled in time.
    inner = fs.BSplineFamily(
        np.linspace(0, final_time, solver.intervals + 1), solver.order - 1, solver.smoothness - 1
    )
    basis = GuessSpanBasis(inner, [cn / GUESS_SCALE, ce / GUESS_SCALE])
    x0 = [boundary.start_km[0], boundary.start_km[1], *v0]
    xf = [boundary.end_km[0], boundary.end_km[1], *vf]
    timepts = np.linspace(0, final_time, solver.collocation_points)
    start = fs.point_to_point(system, timepts, x0, [0, 0], xf, [0, 0], basis=basis)
    t_check = np.linspace(0, final_time, 200)
    start_states, _ = start.eval(t_check)
    tau_check = t_check / final_time
    gap_km = np.max(
        np.hypot(
            start_states[0] - tr.basis.evaluate(cn, tau_check),
            start_states[1] - tr.basis.evaluate(ce, tau_check),
        )
    )
    theirs_runs = []
    for _ in range(THEIRS_REPEATS):
        t0 = time.perf_counter()
        trajectory = fs.point_to_point(
            system, timepts, x0, [0, 0], xf, [0, 0],
            integral_cost=integrand, basis=basis, trajectory_constraints=[constraint],
            minimize_method="SLSQP", minimize_options={"maxiter": 300},
        )  # fmt: skip
        theirs_runs.append(time.perf_counter() - t0)
    theirs_s = statistics.median(theirs_runs)
    t = np.unique(np.concatenate([np.arange(0, final_time, 1.0), [final_time]]))
    states, _ = trajectory.eval(t)
    theirs_samples = TrackSamples(t, states[0], states[1], states[2], states[3])

    rows = []
    for name, samples, seconds in (
        ("lowobs (IPOPT)", ours_samples, ours_s),
        ("flatsys (SLSQP)", theirs_samples, theirs_s),
    ):
        metrics = evaluate_track(
            samples, scenario.radars, vehicle.model_copy(update={"min_turn_radius_km": radius})
        )
        rows.append((name, seconds, reference_cost(scenario, metrics, samples), metrics))
    print(f"fixed-final-time fig7 leg, T = {final_time:.1f} s, {p} coefficients per output")
    print(f"flatsys' start is the guess to within {gap_km:.2e} km")
    print(
        f"{'solver':<18}{'time s':>10}{'ref cost':>12}{'P(detect)':>11}{'min sep km':>12}"
        f"{'v max':>8}{'k max':>8}"
    )
    for name, seconds, cost, m in rows:
        sep = min(r.closest_horizontal_km for r in m.radars)
        print(
            f"{name:<18}{seconds:>10.3f}{cost:>12.1f}{m.detection_probability:>11.3g}{sep:>12.1f}"
            f"{m.speed_max_km_s:>8.4f}{m.max_curvature_per_km:>8.4f}"
        )
    print(
        f"times are medians of {OURS_REPEATS} (lowobs, NLP {tr.evaluation}) and "
        f"{THEIRS_REPEATS} (flatsys) runs"
    )
    print(
        f"lowobs status: {ours_status}, {ours_iterations} iterations; free-T reference solve: "
        f"{reference.ipopt_status}"
    )
    print(f"flatsys status: {trajectory.success} {getattr(trajectory, 'message', '')}")
    print(
        f"time ratio flatsys / lowobs: {rows[1][1] / rows[0][1]:.1f}x; "
        f"reference-cost ratio flatsys / lowobs: {rows[1][2] / rows[0][2]:.3f}"
    )


if __name__ == "__main__":
    main()
