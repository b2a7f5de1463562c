"""Leg-solver benchmark: graph build, cold and warm solves, whole missions (a script, not a test).

Run: .venv/bin/python bench/bench_legs.py [--repeats N]
Prints one table; every figure is measured in this run, on this machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numpy as np

from planner.mission import lateral_offsets, leg_boundary, plan_mission
from planner.scenario import load_scenario
from planner.transcription import LegProblem, LegShape, LegTranscription


def _p90(values: list[float]) -> float:
    return float(np.percentile(values, 90))


def bench_first_leg(name: str, guidance: str, repeats: int) -> dict[str, float | str]:
    scenario = load_scenario(name).model_copy(update={"guidance": guidance})
    shape = LegShape.of(len(scenario.radars), scenario.solver, guidance, scenario.objective)
    t0 = time.perf_counter()
    tr = LegTranscription(shape)
    tr.solver(scenario.solver)  # nlpsol builds the derivative functions here
    build_s = time.perf_counter() - t0
    boundary = leg_boundary(scenario, 0, None)
    problem = LegProblem(
        boundary, scenario.vehicle, scenario.radars, scenario.objective, scenario.solver
    )
    offsets = lateral_offsets(scenario, boundary)
    bowed = [o for o in offsets if o != 0.0] or [0.0]
    straight_cold, bow_cold, warm, warm_iters = [], [], [], []
    rng = np.random.default_rng(1)
    solution = None
    for _ in range(repeats):
        s = tr.solve(problem, tr.guess(boundary, 0.0))
        straight_cold.append(s.solve_time_s)
        s = tr.solve(problem, tr.guess(boundary, bowed[0]))
        bow_cold.append(s.solve_time_s)
        solution = s
    assert solution is not None
    for _ in range(repeats):
        # Warm re-solve after the world moved a little: every radar shifted by up to 0.5 km.
        moved = [
            r.model_copy(
                update={
                    "north_km": r.north_km + rng.uniform(-0.5, 0.5),
                    "east_km": r.east_km + rng.uniform(-0.5, 0.5),
                }
            )
            for r in scenario.radars
        ]
        w = tr.solve(dataclasses.replace(problem, radars=moved), tr.guess(boundary), warm=solution)
        warm.append(w.solve_time_s)
        warm_iters.append(w.iterations)
    return {
        "case": f"{name} leg 1 / {guidance}",
        "build_s": build_s,
        "cold_straight_med_s": statistics.median(straight_cold),
        "cold_bow_med_s": statistics.median(bow_cold),
        "cold_bow_p90_s": _p90(bow_cold),
        "warm_med_s": statistics.median(warm),
        "warm_p90_s": _p90(warm),
        "warm_iters_med": statistics.median(warm_iters),
    }


def bench_mission(name: str, guidance: str) -> tuple[str, float, str]:
    scenario = load_scenario(name).model_copy(update={"guidance": guidance})
    plan_mission(scenario)  # builds (and caches) the transcription
    t0 = time.perf_counter()
    plan = plan_mission(scenario)
    wall = time.perf_counter() - t0
    return f"{name} mission / {guidance}", wall, ",".join(leg.status[:4] for leg in plan.legs)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    rows = [
        bench_first_leg(n, g, args.repeats) for n in ("fig7", "fig8") for g in ("ann_log", "ann")
    ]
    cols = list(rows[0])
    print(" | ".join(f"{c:>20}" for c in cols))
    for row in rows:
        print(
            " | ".join(f"{v:>20.4f}" if isinstance(v, float) else f"{v:>20}" for v in row.values())
        )
    print()
    for name in ("fig7", "fig8", "fig9"):
        case, wall, statuses = bench_mission(name, "ann_log")
        print(f"{case:>28}: {wall:.2f} s wall (multi-starts included), legs {statuses}")


if __name__ == "__main__":
    main()
