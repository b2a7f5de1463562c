"""Leg-solver benchmark: graph build, cold and warm solves of every leg, whole missions.

A script, not a test. Run: .venv/bin/python bench/bench_legs.py [--repeats N] [--guidance ...]
Prints one table; every figure is measured in this run, on this machine.

For each scenario and guidance model the mission is planned once (building and caching the NLPs,
whose build time is reported on its own), then every leg is re-solved on the boundary it had in
that plan, with the radars its NLP models:
- cold, straight: one IPOPT solve from the straight line at top speed;
- cold, best start: one IPOPT solve from the initial guess that won in the plan;
- warm: a re-solve from the previous solution after every radar moved by up to 0.5 km.
Then the whole mission (every multi-start included, NLPs already built) is timed.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numpy as np

from planner.mission import leg_boundary, plan_mission
from planner.scenario import Scenario, load_scenario
from planner.transcription import LegProblem, LegShape, LegTranscription, transcription_for


def _p90(values: list[float]) -> float:
    return float(np.percentile(values, 90))


def _shape(scenario: Scenario, n_radars: int) -> LegShape:
    return LegShape.of(
        n_radars, scenario.solver, scenario.guidance, scenario.objective, scenario.temporal
    )


def build_time_s(scenario: Scenario, n_radars: int) -> float:
    """Time to build a fresh transcription and its IPOPT solver (derivatives included)."""
    t0 = time.perf_counter()
    tr = LegTranscription(_shape(scenario, n_radars))
    tr.solver(scenario.solver)
    return time.perf_counter() - t0


def bench_legs(scenario: Scenario, repeats: int) -> list[dict[str, float | str]]:
    """Cold and warm solve times of every leg of ``scenario``."""
    plan = plan_mission(scenario)
    rng = np.random.default_rng(1)
    rows: list[dict[str, float | str]] = []
    for i, leg in enumerate(plan.legs):
        boundary = leg_boundary(scenario, i, plan.legs[i - 1] if i else None)
        radars = [scenario.radars[k] for k in leg.modelled_radars]
        tr = transcription_for(_shape(scenario, len(radars)))
        problem = LegProblem(
            boundary, scenario.vehicle, radars, scenario.objective, scenario.solver,
            scenario.temporal,
        )  # fmt: skip
        best_offset = min(
            (a for a in leg.attempts if a.reference_cost is not None),
            key=lambda a: float(a.reference_cost or 0.0),
        ).lateral_offset_km
        straight, best, warm, warm_iters = [], [], [], []
        solution = None
        for _ in range(repeats):
            straight.append(tr.solve(problem, tr.guess(boundary, 0.0)).solve_time_s)
            solution = tr.solve(problem, tr.guess(boundary, best_offset))
            best.append(solution.solve_time_s)
        assert solution is not None
        for _ in range(repeats):
            moved = [
                r.model_copy(
                    update={
                        "north_km": r.north_km + rng.uniform(-0.5, 0.5),
                        "east_km": r.east_km + rng.uniform(-0.5, 0.5),
                    }
                )
                for r in radars
            ]
            w = tr.solve(dataclasses.replace(problem, radars=moved), tr.guess(boundary), solution)
            warm.append(w.solve_time_s)
            warm_iters.append(w.iterations)
        rows.append(
            {
                "case": f"{scenario.name} leg {i + 1} / {scenario.guidance}",
                "radars": str(len(radars)),
                "straight_med_s": statistics.median(straight),
                "best_med_s": statistics.median(best),
                "best_p90_s": _p90(best),
                "best_iters": str(solution.iterations),
                "warm_med_s": statistics.median(warm),
                "warm_p90_s": _p90(warm),
                "warm_iters": str(int(statistics.median(warm_iters))),
            }
        )
    return rows


def bench_mission(scenario: Scenario) -> tuple[float, str, int]:
    """Wall time of a whole mission with its NLPs built, leg statuses, number of solves."""
    plan_mission(scenario)  # builds (and caches) the transcriptions
    t0 = time.perf_counter()
    plan = plan_mission(scenario)
    wall = time.perf_counter() - t0
    return (
        wall,
        ",".join(leg.status[:4] for leg in plan.legs),
        sum(len(leg.attempts) for leg in plan.legs),
    )


def main() -> None:
    """Run the benchmark and print its tables."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--guidance", nargs="+", default=["ann_log", "ann", "bspline"])
    parser.add_argument("--scenarios", nargs="+", default=["fig7", "fig8", "fig9"])
    args = parser.parse_args()
    rows: list[dict[str, float | str]] = []
    builds: list[tuple[str, float]] = []
    missions: list[tuple[str, float, str, int]] = []
    for guidance in args.guidance:
        for name in args.scenarios:
            scenario = load_scenario(name).model_copy(update={"guidance": guidance})
            if name == "fig9":
                builds += [
                    (f"{guidance}, {n} radar(s)", build_time_s(scenario, n)) for n in (1, 2, 3)
                ]
            rows += bench_legs(scenario, args.repeats)
            missions.append((f"{name} / {guidance}", *bench_mission(scenario)))
    cols = list(rows[0])
    print(" | ".join(f"{c:>14}" for c in cols))
    for row in rows:
        print(
            " | ".join(f"{v:>14.4f}" if isinstance(v, float) else f"{v:>14}" for v in row.values())
        )
    print()
    for case, seconds in builds:
        print(f"graph + solver build, {case}: {seconds:.2f} s")
    print()
    for case, wall, statuses, solves in missions:
        print(f"mission {case:>16}: {wall:6.2f} s wall, {solves} solves, legs {statuses}")


if __name__ == "__main__":
    main()
