"""Scale-out: study throughput on the local pool and on 1, 2 and 4 Ray workers; a 1,000-plan study.

A script, not a test. Run: .venv/bin/python bench/bench_scale.py [--variants 200] [--batch 1000]
1. The same seeded variants (half fig7, half fig9, each radar moved by a 5 km 1-sigma draw) are
   planned by :class:`service.study_runner.StudyRunner` on the local pool (2 processes) and on a
   local Ray cluster (``ray start --head`` with 4 logical CPUs, started here, a token of its own)
   with 1, 2 and 4 workers, side by side in one run, each after a warm-up so every worker has
   its NLPs loaded. Printed: wall time, plans/min, and scaling efficiency (throughput over the
   1-worker Ray run's times the workers) and against the local pool.
2. ``--batch`` plans of ``--batch-scenario`` (fig7; radars at a 5 km 1-sigma) as one batch
   study on the local pool, with its summary and figure (docs/figures/batch_<scenario>.png).
This machine's core count bounds what more workers can give: it is printed with the table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

# The tests' Ray cluster (tests/ray_cluster.py) is started from the repository's root.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner.scenario import load_scenario
from planner.study import Variant, Variations, draw_variants, finish_table, plot_study
from service.study_runner import Outcome, StudyRunner
from tests.ray_cluster import RayCluster

FIGURES = Path(__file__).resolve().parents[1] / "docs" / "figures"


def variants(count: int, seed: int) -> list[Variant]:
    """Half fig7, half fig9 variants, radars moved by 5 km (1-sigma), renumbered in one list."""
    half = Variations(count=count // 2, seed=seed, radar_sigma_km=5.0, include_nominal=False)
    drawn = [
        *draw_variants(load_scenario("fig7"), half),
        *draw_variants(load_scenario("fig9"), half),
    ]
    return [Variant(i, v.scenario, v.drawn) for i, v in enumerate(drawn)]


def timed(runner: StudyRunner, todo: list[Variant]) -> tuple[float, int]:
    """Plan ``todo``; return (wall s, variants that planned)."""
    ok = []
    started = time.perf_counter()
    runner.run(todo, lambda v, o: ok.append(o[0].get("succeeded")), keep_plan=lambda v: False)
    return time.perf_counter() - started, sum(bool(x) for x in ok)


def throughput(count: int, seed: int) -> None:
    todo = variants(count, seed)
    warm = variants(8, seed + 1)
    print(f"1. {len(todo)} variants (fig7 and fig9 halves), {os.cpu_count()} cores here")
    results: dict[str, tuple[float, int, int]] = {}
    local = StudyRunner("local", 2)
    timed(local, warm)
    results["local pool, 2 processes"] = (*timed(local, todo), 2)
    local.close()
    cluster = RayCluster(nodes=1, cpus=4)
    os.environ.update(cluster.env)
    try:
        for workers in (1, 2, 4):
            runner = StudyRunner("ray", workers)
            timed(runner, warm)
            results[f"Ray, {workers} worker{'s' if workers > 1 else ''}"] = (
                *timed(runner, todo), workers,
            )  # fmt: skip
    finally:
        import ray

        ray.shutdown()  # this process was the cluster's driver: it leaves before the cluster goes
        cluster.stop()
    one = results["Ray, 1 worker"][0]
    local_s = results["local pool, 2 processes"][0]
    print("| executor | workers | wall s | planned | plans/min | efficiency | vs local pool |")
    print("|---|---|---|---|---|---|---|")
    for name, (wall_s, planned, workers) in results.items():
        efficiency = one / (wall_s * workers)
        rate = len(todo) / wall_s * 60
        print(f"| {name} | {workers} | {wall_s:.1f} | {planned}/{len(todo)} | {rate:.0f} | "
              f"{efficiency:.2f} | {local_s / wall_s:.2f} |")  # fmt: skip


def batch(name: str, count: int, seed: int) -> None:
    scenario = load_scenario(name)
    todo = draw_variants(scenario, Variations(count=count, seed=seed, radar_sigma_km=5.0))
    rows: list[dict[str, object]] = []
    nominal: list[dict[str, object]] = []

    def outcome(variant: Variant, result: Outcome) -> None:
        rows.append(result[0])
        if result[1] is not None:
            nominal.append(result[1])
        if len(rows) % 100 == 0:
            print(f"   {len(rows)}/{count} after {time.perf_counter() - started:.0f} s", flush=True)

    runner = StudyRunner("local", 2)
    started = time.perf_counter()
    runner.run(todo, outcome)
    wall_s = time.perf_counter() - started
    runner.close()
    table, summary = finish_table(rows, nominal[0] if nominal else None, todo)
    FIGURES.mkdir(parents=True, exist_ok=True)
    figure = FIGURES / f"batch_{name}.png"
    plot_study(table, summary, figure, f"{name}, {count} variants, radars at 5 km 1-sigma")
    print(f"2. batch study of {count} {name} variants on the local pool (2 processes): "
          f"{wall_s:.0f} s ({count / wall_s * 60:.0f} plans/min)")  # fmt: skip
    keep = {k: summary[k] for k in ("variants", "succeeded", "failed", "expected_detections",
                                    "mission_time_s", "path_length_km", "sensitive_legs",
                                    "nominal_route_expected_detections")}  # fmt: skip
    print(json.dumps(keep, indent=1))
    print(f"   figure: {figure}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", type=int, default=200)
    parser.add_argument("--batch", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--batch-scenario", default="fig7")
    parser.add_argument("--skip-throughput", action="store_true")
    parser.add_argument("--skip-batch", action="store_true")
    args = parser.parse_args()
    if not args.skip_throughput:
        throughput(args.variants, args.seed)
    if not args.skip_batch:
        batch(args.batch_scenario, args.batch, args.seed)


if __name__ == "__main__":
    main()
