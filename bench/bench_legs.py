"""Leg-solver benchmark: graph build, cold and warm solves of every leg, whole missions.

A script, not a test. Run: .venv/bin/python bench/bench_legs.py [--repeats N] [--guidance ...]
Prints one table; every figure is measured in this run, on this machine.

For each scenario and guidance model the mission is planned once (building and caching the NLPs,
whose build time is reported on its own), then every leg is re-solved on the boundary it had in
that plan, with the radars its NLP models:
- cold, straight: one IPOPT solve from the straight start (flown from the leg's initial heading);
- cold, best start: one IPOPT solve from the start that won in the plan (a bow or the zone-free
  flight; the best bow where a straightened retry won, whose spline is a shape of its own);
- warm: a re-solve from the previous solution after every radar moved by up to 0.5 km.
Then the whole mission (every multi-start included, NLPs already built) is timed, with its solves
in threads and (compiled only) in two solver worker processes, and on fig9 a
warm re-plan after a radar moved 0.42 km is set beside the re-planned legs' warm re-solves.
Each of these runs twice, side by side: with the NLP's functions compiled to C
(planner.leg.compiled) and in CasADi's virtual machine (the re-plan compiled only). Build times
(graph, C source, compile from an empty cache, solver load) are a table of their own. The
machine's speed (fig7's plan time) is printed at the start and end, and the CPU time the
hypervisor took from it meanwhile (:class:`machine.MachineWatch`).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from machine import MachineWatch, machine_probe_s

from planner.arrays import FloatArray
from planner.handover import predict_handover
from planner.leg.judging import LegReferences
from planner.leg.problem import LegProblem, LegShape
from planner.leg.results import LegResult
from planner.leg.solver_processes import solver_workers, workers_ready
from planner.leg.start_paths import zone_free_path
from planner.leg.starts import StartStrategy
from planner.leg.transcription import LegTranscription, clear_transcriptions, transcription_for
from planner.mission import MissionPlan, leg_boundary, plan_mission
from planner.replanning import replan
from planner.scenario import Scenario, load_scenario
from planner.updates import apply_update, read_update


def _p90(values: list[float]) -> float:
    return float(np.percentile(values, 90))


def _shape(scenario: Scenario, n_radars: int) -> LegShape:
    return LegShape.of(
        n_radars, scenario.solver, scenario.guidance, scenario.objective, scenario.temporal
    )


@contextmanager
def evaluation(mode: str, cache: Path | None = None) -> Iterator[None]:
    """Plan with the NLPs compiled (``compiled``) or in CasADi's virtual machine (``vm``).

    ``cache`` points the compiled libraries at another directory (an empty one measures a
    compile from scratch). Cached transcriptions are dropped on entry and exit.
    """
    saved = {k: os.environ.get(k) for k in ("LOWOBS_NLP_COMPILE", "LOWOBS_NLP_CACHE")}
    os.environ["LOWOBS_NLP_COMPILE"] = "off" if mode == "vm" else "auto"
    if cache is not None:
        os.environ["LOWOBS_NLP_CACHE"] = str(cache)
    clear_transcriptions()
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        clear_transcriptions()


def build_times(scenario: Scenario, n_radars: int) -> dict[str, float | str]:
    """Times to build a transcription from nothing: graph, C source, compile, solver load."""
    with tempfile.TemporaryDirectory() as empty, evaluation("compiled", Path(empty)):
        t0 = time.perf_counter()
        tr = LegTranscription(_shape(scenario, n_radars))
        t1 = time.perf_counter()
        tr.solver(scenario.solver)
        load_s = time.perf_counter() - t1
    with evaluation("vm"):
        t0_vm = time.perf_counter()
        vm = LegTranscription(_shape(scenario, n_radars))
        vm.solver(scenario.solver)
        vm_s = time.perf_counter() - t0_vm
    return {
        "case": f"{scenario.guidance}, {n_radars} radar(s)",
        "graph_s": tr.graph_time_s,
        "c_source_s": tr.compiled.generate_s,
        "compile_s": tr.compiled.compile_s,
        "load_s": load_s,
        "total_s": t1 - t0 + load_s,
        "status": tr.compiled.status,
        "vm_build_s": vm_s,
    }


def _start_guess(
    strategy: StartStrategy, scenario: Scenario, leg: LegResult
) -> tuple[str, FloatArray]:
    """The start that won in the plan (its name and the NLP's initial point).

    A bow or the zone-free flight is rebuilt as the plan built it; a start on a spline of its own
    (the straightened retry) or from a previous plan is not, and the best bow stands in for it.
    """
    winner = min(
        (a for a in leg.attempts if a.reference_cost is not None),
        key=lambda a: float(a.reference_cost or 0.0),
    )
    boundary, t0_s = strategy.problem.boundary, float(leg.samples.t_s[0])
    path = zone_free_path(scenario, boundary, t0_s) if winner.start == "zone_free" else None
    if path is not None:
        return "zone_free", strategy.through(path)
    if winner.start != "bowed":
        bows = [a for a in leg.attempts if a.start == "bowed" and a.reference_cost is not None]
        winner = min(bows, key=lambda a: float(a.reference_cost or 0.0))
    return f"bow {winner.lateral_offset_km:+.0f} km", strategy.initial_guess(
        winner.lateral_offset_km
    )


def bench_legs(scenario: Scenario, repeats: int, mode: str) -> list[dict[str, float | str]]:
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
        # The starts as the plan made them: the straight one flown from the initial heading.
        references = LegReferences.of(scenario, boundary, float(leg.samples.t_s[0]))
        flyable = references.flyable.samples if references.flyable_differs else None
        strategy = StartStrategy(scenario, problem, tr, flyable)
        start_name, start_guess = _start_guess(strategy, scenario, leg)
        straight, best, warm, warm_iters = [], [], [], []
        solution = None
        for _ in range(repeats):
            straight.append(tr.solve(problem, strategy.initial_guess(0.0)).solve_time_s)
            solution = tr.solve(problem, start_guess)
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
                "case": f"{scenario.name} leg {i + 1} / {scenario.guidance} / {mode}",
                "radars": str(len(radars)),
                "best_start": start_name,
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


#: The re-plan measured against the legs' warm re-solves: R2 moved 0.42 km, handed over at 1400 s
#: (the three legs whose corridors hold R2 are re-solved from their old tracks).
REPLAN_MOVE = {"move_radars": [{"name": "R2", "north_km": 200.3, "east_km": 50.3}]}
REPLAN_HANDOVER_S = 1400.0


def bench_replan(
    scenario: Scenario, repeats: int, warm_rows: list[dict[str, float | str]]
) -> list[dict[str, float | str]]:
    """A warm re-plan after a radar move (:data:`REPLAN_MOVE`), leg by leg, beside ``warm_rows``.

    For each re-planned leg: its IPOPT time (every solve the re-plan made of it) and iterations,
    that leg's warm re-solve from the table above and their ratio; then the whole re-plan's solve
    step (scoring on the tables, the limit check and its repairs included) per re-planned leg.
    """
    plan = plan_mission(scenario).to_document()
    update = read_update(REPLAN_MOVE)
    handover = predict_handover(plan, REPLAN_HANDOVER_S)
    changed = apply_update(plan.scenario, update, handover.leg + 1)
    replan(plan, changed, update, handover)  # the shapes built
    per_leg: dict[int, list[tuple[float, int]]] = {}
    whole: list[float] = []
    legs: list[int] = []
    for _ in range(repeats):
        result = replan(plan, changed, update, handover)
        legs = result.replanned
        whole.append(result.timings.solve_s / max(len(legs), 1))
        for j in legs:
            attempts = result.document.legs[j].attempts
            per_leg.setdefault(j, []).append(
                (sum(a.solve_time_s for a in attempts), sum(a.iterations for a in attempts))
            )
    warm = {
        int(str(row["case"]).split(" leg ")[1].split(" ")[0]) - 1: float(row["warm_med_s"])
        for row in warm_rows
        if str(row["case"]).startswith(f"{scenario.name} leg ")
        and str(row["case"]).endswith(f"/ {scenario.guidance} / compiled")
    }
    rows: list[dict[str, float | str]] = []
    for j in legs:
        ipopt_s = statistics.median(t for t, _ in per_leg[j])
        rows.append(
            {
                "case": f"{scenario.name} leg {j + 1}, re-planned",
                "ipopt_med_s": ipopt_s,
                "iterations": str(int(statistics.median(n for _, n in per_leg[j]))),
                "warm_med_s": warm[j],
                "ratio": ipopt_s / warm[j],
            }
        )
    mean_warm = statistics.fmean(warm[j] for j in legs)
    rows.append(
        {
            "case": "whole re-plan, per leg",
            "ipopt_med_s": statistics.median(whole),
            "iterations": "-",
            "warm_med_s": mean_warm,
            "ratio": statistics.median(whole) / mean_warm,
        }
    )
    return rows


def bench_mission(scenario: Scenario, repeats: int) -> tuple[float, float, str, int]:
    """Median and p90 wall time of a whole mission with its NLPs built, statuses, solves."""
    plan_mission(scenario)  # builds (and caches) the transcriptions
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        plan = plan_mission(scenario)
        walls.append(time.perf_counter() - t0)
    return (
        statistics.median(walls),
        _p90(walls),
        ",".join(leg.status[:4] for leg in plan.legs),
        sum(len(leg.attempts) for leg in plan.legs),
    )


def bench_mission_in_workers(scenario: Scenario, repeats: int) -> tuple[float, float, bool]:
    """Median and p90 of the mission with the solves in two worker processes, as the service
    plans (:mod:`planner.leg.solver_processes`); and whether the plan is the threads' one."""
    in_threads = _plan_outcome(plan_mission(scenario))
    with solver_workers(2):
        while not workers_ready():
            time.sleep(0.05)
        median, p90, _, _ = bench_mission(scenario, repeats)  # its first plan loads the solvers
        same = _plan_outcome(plan_mission(scenario)) == in_threads
    return median, p90, same


def _plan_outcome(plan: MissionPlan) -> list[tuple[str, float, list[int]]]:
    """Each leg's status, cost on the tables and its attempts' iterations (not their times)."""
    return [
        (leg.status, leg.reference_cost, [a.iterations for a in leg.attempts]) for leg in plan.legs
    ]


def _table(rows: list[dict[str, float | str]]) -> None:
    if not rows:
        return
    cols = list(rows[0])
    print(" | ".join(f"{c:>14}" for c in cols))
    for row in rows:
        print(
            " | ".join(f"{v:>14.4f}" if isinstance(v, float) else f"{v:>14}" for v in row.values())
        )
    print()


def main() -> None:
    """Run the benchmark and print its tables."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--mission-repeats", type=int, default=3)
    parser.add_argument("--guidance", nargs="+", default=["ann_log", "ann", "bspline"])
    parser.add_argument("--scenarios", nargs="+", default=["fig7", "fig8", "fig9"])
    parser.add_argument("--evaluation", nargs="+", default=["compiled", "vm"])
    args = parser.parse_args()
    watch = MachineWatch()
    print(f"machine probe at the start: fig7 planned in {machine_probe_s():.3f} s")
    rows: list[dict[str, float | str]] = []
    builds: list[dict[str, float | str]] = []
    missions: list[dict[str, float | str]] = []
    replans: list[dict[str, float | str]] = []
    for guidance in args.guidance:
        for name in args.scenarios:
            scenario = load_scenario(name).model_copy(update={"guidance": guidance})
            if name == "fig9":
                builds += [build_times(scenario, n) for n in (1, 2, 3)]
            for mode in args.evaluation:
                with evaluation(mode):
                    rows += bench_legs(scenario, args.repeats, mode)
                    median, p90, statuses, solves = bench_mission(scenario, args.mission_repeats)
                    workers = (
                        bench_mission_in_workers(scenario, args.mission_repeats)
                        if mode == "compiled"
                        else None
                    )
                    if name == "fig9" and guidance == "ann_log" and mode == "compiled":
                        replans = bench_replan(scenario, args.repeats, rows)
                missions.append(
                    {
                        "case": f"{name} / {guidance} / {mode}",
                        "threads_med_s": median,
                        "threads_p90_s": p90,
                        "workers_med_s": workers[0] if workers else "-",
                        "workers_p90_s": workers[1] if workers else "-",
                        "same_plan": ("yes" if workers[2] else "NO") if workers else "-",
                        "solves": str(solves),
                        "legs": statuses,
                    }
                )
    _table(rows)
    print("graph and solver build from an empty cache (compiled) and in the virtual machine")
    _table(builds)
    print(
        "whole missions, every multi-start included, NLPs built: solves in threads, and in two"
        " solver worker processes (as the service and `lowobs fly` plan)"
    )
    _table(missions)
    print(
        "re-plan of fig9 after R2 moved 0.42 km (handover at 1400 s), compiled, against each"
        " leg's warm re-solve above"
    )
    _table(replans)
    print(f"machine probe at the end: fig7 planned in {machine_probe_s():.3f} s")
    print(watch.line())


if __name__ == "__main__":
    main()
