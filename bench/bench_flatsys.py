"""lowobs vs python-control's flatsys on a fixed-final-time fig7 leg (a script, not a test).

Both solve the same problem: the fig7 leg with the final time fixed to lowobs' optimum, the same
initial and final position, the same B-spline space (10 intervals, order 5, smoothness 4: 14
coefficients per output), the same 50 cost points, speed and turn-radius limits at the same points,
and the same integrand W_t + W_r sum_k -ln(1 - 0.99 PD_k) / scan_k with the ann_log guidance and the
smooth zone edge. flatsys needs the final velocity too; it gets lowobs' own. flatsys runs scipy
SLSQP with finite-difference gradients; lowobs runs IPOPT with exact derivatives. lowobs starts
from its bowed guess; flatsys' point_to_point takes no initial guess (NotImplementedError in
0.10.2) and starts from its own minimum-norm solution of the endpoint conditions. Each result is
then scored by the reference evaluator.

Run: .venv/bin/python bench/bench_flatsys.py   (needs: pip install control)
"""

from __future__ import annotations

import dataclasses
import time

import control.flatsys as fs
import numpy as np
from scipy.optimize import NonlinearConstraint

from planner.detection import PD_LOG_CAP
from planner.evaluation import TrackSamples, evaluate_track
from planner.geometry import radar_geometry
from planner.guidance import load_guidance
from planner.mission import lateral_offsets, leg_boundary, reference_cost, sample_leg
from planner.scenario import load_scenario
from planner.transcription import (
    ZONE_EDGE_WIDTH_KM,
    LegProblem,
    LegShape,
    LegTranscription,
)


def main() -> None:
    scenario = load_scenario("fig7")
    solver = scenario.solver
    shape = LegShape.of(len(scenario.radars), solver, scenario.guidance, scenario.objective)
    tr = LegTranscription(shape)
    boundary = leg_boundary(scenario, 0, None)
    offset = next(o for o in lateral_offsets(scenario, boundary) if o > 0)
    free = LegProblem(boundary, scenario.vehicle, scenario.radars, scenario.objective, solver)
    reference = tr.solve(free, tr.guess(boundary, offset))
    final_time = reference.final_time_s
    # lowobs on the fixed-final-time problem: T pinned, final position exact (1 m).
    fixed_solver = solver.model_copy(update={"final_radius_km": 0.001})
    fixed = dataclasses.replace(free, solver=fixed_solver)
    lbx, ubx, lbg, ubg = tr.bounds(fixed)
    theta = final_time / (boundary.length_km / scenario.vehicle.speed_max_km_s)
    p = tr.basis.n_coefficients
    nlpsol = tr.solver(fixed_solver)
    guess = tr.guess(boundary, offset)
    guess[2 * p] = theta
    lbx[2 * p] = ubx[2 * p] = theta
    t0 = time.perf_counter()
    out = nlpsol(x0=guess, p=tr.parameters(fixed), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    ours_s = time.perf_counter() - t0
    x = np.asarray(out["x"]).ravel()
    ours = dataclasses.replace(
        reference,
        coefficients_north=boundary.start_km[0] + boundary.length_km * x[:p],
        coefficients_east=boundary.start_km[1] + boundary.length_km * x[p : 2 * p],
        final_time_s=final_time,
    )
    ours_samples = sample_leg(tr, ours, 0.0)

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
                state[0],
                state[1],
                scenario.vehicle.altitude_km,
                state[2],
                state[3],
                radar.north_km,
                radar.east_km,
                radar.up_km,
            )
            pd = float(
                np.clip(
                    model.pd(
                        model.signature(geo.elevation_rad, geo.azimuth_rad), geo.slant_range_km
                    ),
                    0,
                    1,
                )
            )
            inside = 0.5 * (
                1
                + np.tanh(
                    (radar.engagement_radius_km - geo.horizontal_range_km) / ZONE_EDGE_WIDTH_KM
                )
            )
            hazard += -np.log(1 - PD_LOG_CAP * pd * inside) / radar.scan_period_s
        return weights.time_weight + weights.risk_weight * hazard

    vmin, vmax = scenario.vehicle.speed_min_km_s, scenario.vehicle.speed_max_km_s
    radius = scenario.vehicle.min_turn_radius_km

    def limits(state: np.ndarray, inp: np.ndarray) -> np.ndarray:
        vn, ve, an, ae = state[2], state[3], inp[0], inp[1]
        speed_sq = vn**2 + ve**2
        return np.array([speed_sq, (vn * ae - ve * an) * radius / speed_sq**1.5])

    constraint = (NonlinearConstraint, limits, [vmin**2, -1.0], [vmax**2, 1.0])
    basis = fs.BSplineFamily(
        np.linspace(0, final_time, solver.intervals + 1), solver.order - 1, solver.smoothness - 1
    )
    v0 = ours_samples.velocity_north_km_s[0], ours_samples.velocity_east_km_s[0]
    vf = ours_samples.velocity_north_km_s[-1], ours_samples.velocity_east_km_s[-1]
    x0 = [boundary.start_km[0], boundary.start_km[1], *v0]
    xf = [boundary.end_km[0], boundary.end_km[1], *vf]
    timepts = np.linspace(0, final_time, solver.collocation_points)
    t0 = time.perf_counter()
    trajectory = fs.point_to_point(
        system,
        timepts,
        x0,
        [0, 0],
        xf,
        [0, 0],
        integral_cost=integrand,
        basis=basis,
        trajectory_constraints=[constraint],
        minimize_method="SLSQP",
        minimize_options={"maxiter": 300},
    )
    theirs_s = time.perf_counter() - t0
    t = np.unique(np.concatenate([np.arange(0, final_time, 1.0), [final_time]]))
    states, _ = trajectory.eval(t)
    theirs_samples = TrackSamples(t, states[0], states[1], states[2], states[3])

    vehicle = scenario.vehicle
    rows = []
    for name, samples, seconds in (
        ("lowobs (IPOPT)", ours_samples, ours_s),
        ("flatsys (SLSQP)", theirs_samples, theirs_s),
    ):
        metrics = evaluate_track(samples, scenario.radars, vehicle.altitude_km, radius)
        rows.append((name, seconds, reference_cost(scenario, metrics, samples), metrics))
    print(f"fixed-final-time fig7 leg, T = {final_time:.1f} s, {p} coefficients per output")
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
    print(f"flatsys status: {trajectory.success} {getattr(trajectory, 'message', '')}")
    print(
        f"time ratio flatsys / lowobs: {rows[1][1] / rows[0][1]:.1f}x; "
        f"reference-cost ratio flatsys / lowobs: {rows[1][2] / rows[0][2]:.3f}"
    )


if __name__ == "__main__":
    main()
