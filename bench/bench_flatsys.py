"""lowobs vs python-control's flatsys on the same fixed-final-time fig7 leg (a script, not a test).

The same problem for both, stated once here:
- the fig7 leg, final time fixed at lowobs' own free-time optimum T* (flatsys has no free time);
- the same boundary conditions: start and end position, start and end velocity (the common
  start's, each clipped into [v_min, v_max]), zero acceleration at both ends (flatsys'
  point_to_point pins the inputs there, so lowobs gets the same four equalities);
- the same B-spline space (10 intervals, order 5, smoothness 4: 14 coefficients per output), and
  the same 100 points for the cost quadrature and for the speed and turn-radius limits (lowobs'
  corridor is turned off: flatsys has none);
- the same integrand W_t + W_r sum_k -ln(1 - 0.99 PD_k) / scan_k with the ann_log guidance and
  the smooth zone edge, and the same start: lowobs' bowed guess flown at constant speed (flatsys'
  point_to_point takes no initial guess, so its basis spans the same space with one B-spline
  replaced by the guess curve, which makes its minimum-norm start the guess).
flatsys runs scipy SLSQP with finite-difference gradients; lowobs runs IPOPT with exact
derivatives, its NLP (the leg's, with the four end equalities added) compiled to C (the compile
time is printed). A free-T variant of lowobs (same conditions, T free) is printed beside. Every
solution is scored by the reference evaluator and checked on 1 s samples (planner.limits).

Run: .venv/bin/python bench/bench_flatsys.py   (needs: pip install -e '.[bench]')
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import tempfile
import time
from importlib.metadata import version
from typing import Any

import casadi as ca
import control.flatsys as fs
import numpy as np
from scipy.optimize import NonlinearConstraint

from planner.detection import PD_CAP
from planner.evaluation import FlightMetrics, evaluate_track
from planner.geometry import radar_geometry
from planner.guidance import load_guidance
from planner.leg.compiled import compile_nlp
from planner.leg.detection_cost import ZONE_EDGE_WIDTH_KM
from planner.leg.judging import reference_cost
from planner.leg.problem import LegProblem, LegShape
from planner.leg.solver import ipopt_options
from planner.leg.starts import lateral_offsets
from planner.leg.transcription import LegTranscription
from planner.mission import leg_boundary
from planner.scenario import load_scenario
from planner.track import TrackSamples

GUESS_SCALE = 1e3
OURS_REPEATS = 7
THEIRS_REPEATS = 3
POINTS = 100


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


def _clipped(velocity: tuple[float, float], low: float, high: float) -> tuple[float, float]:
    speed = float(np.hypot(*velocity))
    scale = min(max(speed, low), high) / speed
    return velocity[0] * scale, velocity[1] * scale


def _with_end_equalities(tr: LegTranscription) -> tuple[dict[str, Any], int]:
    """The leg NLP with start/end velocity and zero start/end acceleration as equality rows.

    The rows are scaled like the NLP's own (velocities by v_max, accelerations in leg lengths per
    tau squared); the velocity targets are four extra parameters, (n(0), n(1), e(0), e(1)) / v_max.
    """
    nlp, layout, basis = tr.nlp, tr.leg_nlp.variables, tr.basis
    x, par = nlp["x"], nlp["p"]
    target = ca.MX.sym("ends", 4)
    theta = x[layout.theta]
    xi_n, xi_e = x[layout.north], x[layout.east]
    ends = np.array([0.0, 1.0])
    d1, d2 = (ca.DM(basis.matrix(ends, d)) for d in (1, 2))
    # Scaled: d/dtau of xi is (L / v_max) / T * v / L ... = v / (v_max theta) in the NLP's units.
    velocity = ca.vertcat(ca.mtimes(d1, xi_n), ca.mtimes(d1, xi_e)) / theta
    acceleration = ca.vertcat(ca.mtimes(d2, xi_n), ca.mtimes(d2, xi_e))
    rows = ca.vertcat(velocity - target, acceleration)
    extended = {
        "x": x,
        "p": ca.vertcat(par, target),
        "f": nlp["f"],
        "g": ca.vertcat(nlp["g"], rows),
    }
    return extended, int(rows.numel())


def _score(scenario: Any, samples: TrackSamples) -> tuple[float, FlightMetrics]:
    metrics = evaluate_track(samples, scenario.radars, scenario.vehicle)
    return reference_cost(scenario, metrics, samples), metrics


def main() -> None:
    """Run both solvers on the same problem and print the comparison."""
    scenario = load_scenario("fig7")
    vehicle = scenario.vehicle
    solver = scenario.solver.model_copy(
        update={"collocation_points": POINTS, "constraint_points": POINTS, "corridor_km": 1e4}
    )
    scenario = scenario.model_copy(update={"solver": solver})
    shape = LegShape.of(len(scenario.radars), solver, scenario.guidance, scenario.objective)
    tr = LegTranscription(shape)
    p = tr.basis.n_coefficients
    boundary = leg_boundary(scenario, 0, None)
    offset = next(o for o in lateral_offsets(scenario, boundary) if o > 0)
    length, vmax, vmin = boundary.length_km, vehicle.speed_max_km_s, vehicle.speed_min_km_s
    free = LegProblem(boundary, vehicle, scenario.radars, scenario.objective, solver)
    reference = tr.solve(free, tr.guess(boundary, offset))
    final_time = reference.final_time_s
    theta = final_time / (length / vmax)

    # The common start: the bowed guess, flown in the fixed final time; its end velocities,
    # clipped into the speed bounds, are both solvers' boundary conditions.
    guess = tr.guess(boundary, offset)
    guess[2 * p] = theta
    cn = boundary.start_km[0] + length * guess[:p]
    ce = boundary.start_km[1] + length * guess[p : 2 * p]
    d1 = tr.basis.matrix(np.array([0.0, 1.0]), 1) / final_time
    v0 = _clipped((float(d1[0] @ cn), float(d1[0] @ ce)), vmin, vmax)
    vf = _clipped((float(d1[1] @ cn), float(d1[1] @ ce)), vmin, vmax)

    # lowobs: the leg's NLP plus the four end equalities, compiled; final position to 1 m.
    exact = dataclasses.replace(free, solver=solver.model_copy(update={"final_radius_km": 0.001}))
    nlp, extra_rows = _with_end_equalities(tr)
    options: dict[str, Any] = {
        "ipopt": ipopt_options(solver, False), "print_time": False, "calc_lam_p": False,
    }  # fmt: skip
    with tempfile.TemporaryDirectory() as cache:  # a cold compile, whatever is cached
        os.environ["LOWOBS_NLP_CACHE"] = cache
        t0 = time.perf_counter()
        compiled = compile_nlp(nlp, f"{shape.identifier}_flatsys_ends")
        compile_s = time.perf_counter() - t0
        del os.environ["LOWOBS_NLP_CACHE"]
        library = compiled.library
        nlpsol = (
            ca.nlpsol("ends", "ipopt", str(library), options)
            if library is not None
            else ca.nlpsol("ends", "ipopt", nlp, {**options, "expand": True})
        )
    lbx, ubx, lbg, ubg = tr.bounds(exact)
    lbg, ubg = (
        np.concatenate([lbg, np.zeros(extra_rows)]),
        np.concatenate([ubg, np.zeros(extra_rows)]),
    )
    # In the rows' order: north at both ends, then east at both ends.
    par = np.concatenate([tr.parameters(exact), np.array([v0[0], vf[0], v0[1], vf[1]]) / vmax])

    def ours(fixed_time: bool) -> tuple[float, Any, dict[str, Any]]:
        lo, hi = lbx.copy(), ubx.copy()
        if fixed_time:
            lo[2 * p] = hi[2 * p] = theta
        args = {"x0": guess, "p": par, "lbx": lo, "ubx": hi, "lbg": lbg, "ubg": ubg}
        nlpsol(**args)  # warm-up
        runs, out = [], None
        for _ in range(OURS_REPEATS):
            t_start = time.perf_counter()
            out = nlpsol(**args)
            runs.append(time.perf_counter() - t_start)
        return statistics.median(runs), out, dict(nlpsol.stats())

    def samples_of(x: np.ndarray) -> TrackSamples:
        solved = dataclasses.replace(
            reference,
            coefficients_north=boundary.start_km[0] + length * x[:p],
            coefficients_east=boundary.start_km[1] + length * x[p : 2 * p],
            final_time_s=float(x[2 * p]) * length / vmax,
        )
        return tr.trajectory(solved, 0.0).sample()

    ours_s, ours_out, ours_stats = ours(fixed_time=True)
    free_s, free_out, free_stats = ours(fixed_time=False)

    # flatsys: flat outputs n, e; state (n, e, vn, ve), input (an, ae).
    def forward(
        state: np.ndarray, inp: np.ndarray, params: dict[str, Any] | None = None
    ) -> list[np.ndarray]:
        return [np.array([state[0], state[2], inp[0]]), np.array([state[1], state[3], inp[1]])]

    def reverse(
        zflag: list[np.ndarray], params: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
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
    timepts = np.linspace(0, final_time, POINTS)
    theirs_runs = []
    for _ in range(THEIRS_REPEATS):
        t_start = time.perf_counter()
        trajectory = fs.point_to_point(
            system, timepts, x0, [0, 0], xf, [0, 0],
            integral_cost=integrand, basis=basis, trajectory_constraints=[constraint],
            minimize_method="SLSQP", minimize_options={"maxiter": 300},
        )  # fmt: skip
        theirs_runs.append(time.perf_counter() - t_start)
    theirs_s = statistics.median(theirs_runs)
    t = np.unique(np.concatenate([np.arange(0, final_time, 1.0), [final_time]]))
    states, _ = trajectory.eval(t)
    theirs_samples = TrackSamples(t, states[0], states[1], states[2], states[3])

    rows = [
        ("lowobs (IPOPT), T fixed", ours_s, samples_of(np.asarray(ours_out["x"]).ravel()),
         f"{ours_stats['return_status']}, {ours_stats['iter_count']} it."),
        ("flatsys (SLSQP), T fixed", theirs_s, theirs_samples,
         f"success={trajectory.success}"),
        ("lowobs (IPOPT), T free", free_s, samples_of(np.asarray(free_out["x"]).ravel()),
         f"{free_stats['return_status']}, {free_stats['iter_count']} it."),
    ]  # fmt: skip
    print(f"fig7 leg, T = {final_time:.1f} s (lowobs' free-time optimum), {p} coefficients per "
          f"output, {POINTS} cost and limit points, v0 = {np.hypot(*v0):.4f}, "
          f"vf = {np.hypot(*vf):.4f} km/s, zero end accelerations")  # fmt: skip
    print(f"versions: casadi {version('casadi')}, scipy {version('scipy')}, control "
          f"{version('control')}; lowobs NLP compile {compile_s:.2f} s "
          f"({'compiled' if compiled.library else 'virtual machine'})")  # fmt: skip
    print(f"{'solver':<26}{'time s':>9}{'ref cost':>11}{'P(det)':>8}{'sep km':>8}"
          f"{'v max':>8}{'v min':>8}{'R min':>7}  status")  # fmt: skip
    costs = []
    for name, seconds, samples, status in rows:
        cost, m = _score(scenario, samples)
        costs.append(cost)
        sep = min(r.closest_horizontal_km for r in m.radars)
        lim = m.limits
        assert lim is not None
        print(f"{name:<26}{seconds:>9.3f}{cost:>11.1f}{m.detection_probability:>8.3g}{sep:>8.1f}"
              f"{lim.speed_max_ratio:>8.4f}{lim.speed_min_ratio:>8.4f}"
              f"{lim.turn_radius_ratio:>7.3f}  {status}")  # fmt: skip
    print(
        f"times: medians of {OURS_REPEATS} (lowobs) and {THEIRS_REPEATS} (flatsys) solves; "
        "v max / v min / R min are ratios to the limits on 1 s samples"
    )
    print(f"fixed T: flatsys / lowobs time {theirs_s / ours_s:.1f}x, reference cost "
          f"{costs[1] / costs[0]:.4f}x")  # fmt: skip


if __name__ == "__main__":
    main()
