"""The planning commands: ``lowobs guidance report|fit``, ``lowobs plan``, ``lowobs batch``."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from planner.evaluation import FlightMetrics


def add_planning_commands(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``guidance``, ``plan`` and ``batch`` to the ``lowobs`` command."""
    guidance = commands.add_parser("guidance", help="guidance models: fit and report")
    guidance_commands = guidance.add_subparsers(dest="guidance_command", required=True)

    report = guidance_commands.add_parser("report", help="fit errors and sanity of every model")
    report.add_argument("--json", action="store_true", help="print the report as JSON")
    report.add_argument("--plot", metavar="DIR", help="write PNG figures to DIR")
    report.set_defaults(handler=_guidance_report)

    fit = guidance_commands.add_parser("fit", help="retrain the networks (needs torch)")
    fit.add_argument("--out", metavar="PATH", help="weights file (default: the shipped one)")
    fit.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    fit.add_argument("--restarts", type=int, default=8, help="initialisations per network")
    fit.add_argument(
        "--only", action="append", metavar="KEY",
        help="retrain only this network (repeatable), keeping the others in the file",
    )  # fmt: skip
    fit.set_defaults(handler=_guidance_fit)

    plan = commands.add_parser("plan", help="plan a mission (built-in name or JSON path)")
    plan.add_argument("scenario", help="fig7, fig8, fig9 or a scenario JSON file")
    plan.add_argument("--guidance", help="guidance model (overrides the scenario's)")
    plan.add_argument("--json", metavar="OUT", help="write the plan JSON here")
    plan.add_argument("--plot", metavar="OUT.png", help="write the ground-track figure here")
    plan.set_defaults(handler=_plan)

    batch = commands.add_parser(
        "batch", help="a batch study: the scenario planned under seeded variations; writes "
        "table.csv, table.parquet, summary.json and study.png",
    )  # fmt: skip
    batch.add_argument("scenario", help="built-in name or path to a scenario JSON")
    batch.add_argument("--count", type=int, default=100, help="variants, the nominal one first")
    batch.add_argument("--seed", type=int, default=0)
    batch.add_argument("--radar-sigma-km", type=float, default=0.0,
                       help="1-sigma of each radar's north and east position")  # fmt: skip
    batch.add_argument("--speed-max-km-s", type=float, nargs=2, metavar=("LOW", "HIGH"),
                       help="top speed drawn uniformly in [LOW, HIGH]")  # fmt: skip
    batch.add_argument("--risk-weight", type=float, nargs=2, metavar=("LOW", "HIGH"),
                       help="risk weight drawn log-uniformly in [LOW, HIGH]")  # fmt: skip
    batch.add_argument("--guidance", help="guidance models to draw among, comma-separated")
    batch.add_argument(
        "--no-nominal", action="store_true",
        help="draw variant 0 too (no nominal plan or nominal-route column)",
    )  # fmt: skip
    batch.add_argument(
        "--executor", choices=("local", "ray"), default="local",
        help="local processes, or Ray tasks on the cluster at RAY_ADDRESS",
    )  # fmt: skip
    batch.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    batch.add_argument("--out", default="batch", help="folder of the outputs (made if missing)")
    batch.set_defaults(handler=_batch)


def _guidance_report(args: argparse.Namespace) -> int:
    from planner.guidance.report import build_report, format_report

    report = build_report()
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_report(report))
    if args.plot:
        from planner.guidance.plots import write_guidance_plots

        paths = write_guidance_plots(Path(args.plot))
        print(f"wrote {len(paths)} plots to {args.plot}", file=sys.stderr)
    return 0


def _guidance_fit(args: argparse.Namespace) -> int:
    try:
        from planner.guidance.training import TrainingConfig, train_all, write_weights
    except ImportError as exc:  # pragma: no cover - depends on the environment
        print(
            f"lowobs guidance fit needs torch (pip install 'lowobs[train]'): {exc}", file=sys.stderr
        )
        return 2
    from tqdm import tqdm

    from planner.guidance.ann import default_weights_path
    from planner.guidance.training import datasets

    out = Path(args.out) if args.out else default_weights_path()
    config = TrainingConfig(seed=args.seed, restarts=args.restarts)
    known = list(datasets())
    only = args.only or known
    unknown = [k for k in only if k not in known]
    if unknown:
        print(
            f"lowobs guidance fit: --only got {unknown}, expected some of {known}", file=sys.stderr
        )
        return 2
    with tqdm(total=len(only), desc="training guidance networks", unit="net") as bar:

        def progress(key: str) -> None:
            bar.set_postfix_str(key)
            bar.update(1)

        document = train_all(config, progress=progress, only=only)
    if args.only and out.exists():
        # Retrain some networks, keep the others: merge into the existing file.
        merged = json.loads(out.read_text(encoding="utf-8"))
        merged["networks"].update(document["networks"])
        merged["trained_with"] = {
            **merged.get("trained_with", {}),
            "last_update": document["trained_with"],
        }
        document = merged
    write_weights(document, out)
    print(f"wrote {out}", file=sys.stderr)
    return 0


def _plan(args: argparse.Namespace) -> int:
    from pydantic import ValidationError
    from tqdm import tqdm

    from planner import load_scenario, plan

    try:
        scenario = load_scenario(args.scenario)
        if args.guidance:
            scenario = scenario.model_validate({**scenario.model_dump(), "guidance": args.guidance})
    except (FileNotFoundError, ValidationError, ValueError) as exc:
        print(f"lowobs plan: {exc}", file=sys.stderr)
        return 2
    with tqdm(desc=f"planning {scenario.name}", unit="solve") as bar:

        def progress(what: object) -> None:
            bar.set_postfix_str(str(what))
            bar.update(1)

        mission = plan(scenario, progress)
    for leg in mission.legs:
        m = leg.metrics
        print(
            f"leg {leg.index + 1}: {leg.status} ({leg.ipopt_status}, {leg.iterations} it, "
            f"{leg.solve_time_s:.2f} s) T={leg.final_time_s:.0f} s, P(detect)="
            f"{m.detection_probability:.3g}, expected detections {m.expected_detections:.3g}"
        )
    print(summary_line(mission.metrics, mission.straight_line_metrics))
    if args.json:
        Path(args.json).write_text(mission.to_document().model_dump_json() + "\n", encoding="utf-8")
    if args.plot:
        from planner.plots import plot_mission

        plot_mission(mission, Path(args.plot))
    return 0 if mission.succeeded else 1


def _batch(args: argparse.Namespace) -> int:
    """Plan a batch study here (local workers or Ray) and write its table, summary and figure."""
    from pydantic import ValidationError
    from tqdm import tqdm

    from planner import load_scenario
    from planner.study import (
        ParquetUnavailableError,
        Variant,
        Variations,
        draw_variants,
        finish_table,
        plot_study,
        write_table,
    )
    from service.study_runner import Outcome, StudyRunner

    try:
        scenario = load_scenario(args.scenario)
        variations = Variations(
            count=args.count, seed=args.seed, radar_sigma_km=args.radar_sigma_km,
            speed_max_km_s=args.speed_max_km_s, risk_weight=args.risk_weight,
            guidance=args.guidance.split(",") if args.guidance else None,
            include_nominal=not args.no_nominal,
        )  # fmt: skip
        variants = draw_variants(scenario, variations)
    except (FileNotFoundError, ValidationError, ValueError) as exc:
        print(f"lowobs batch: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, object]] = []
    nominal: list[dict[str, object]] = []
    started = time.monotonic()
    with tqdm(total=len(variants), desc=f"batch of {scenario.name}", unit="plan") as bar:

        def outcome(variant: Variant, result: Outcome) -> None:
            rows.append(result[0])
            if result[1] is not None:
                nominal.append(result[1])
            bar.set_postfix(failed=sum(not r.get("succeeded") for r in rows))
            bar.update(1)

        runner = StudyRunner(args.executor, args.workers)
        try:
            runner.run(variants, outcome)
        finally:
            runner.close()
    wall_s = time.monotonic() - started
    table, summary = finish_table(rows, nominal[0] if nominal else None, variants)
    summary["wall_time_s"] = wall_s
    write_table(table, out / "table.csv", "csv")
    try:
        write_table(table, out / "table.parquet", "parquet")
    except ParquetUnavailableError as exc:
        print(f"lowobs batch: no table.parquet: {exc}", file=sys.stderr)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    plot_study(table, summary, out / "study.png", f"{scenario.name} study")
    detections = summary["expected_detections"] or {}
    nominal_route = summary["nominal_route_expected_detections"] or {}
    print(
        f"{summary['succeeded']} of {summary['variants']} planned in {wall_s:.1f} s "
        f"({summary['variants'] / wall_s * 60:.0f} plans/min); expected detections p10/p50/p90 "
        f"{detections.get('p10', float('nan')):.3g}/{detections.get('p50', float('nan')):.3g}/"
        f"{detections.get('p90', float('nan')):.3g}; the nominal route among the variants' "
        f"radars {nominal_route.get('p10', float('nan')):.3g}/"
        f"{nominal_route.get('p50', float('nan')):.3g}/{nominal_route.get('p90', float('nan')):.3g}"
        f"; sensitive legs {[k + 1 for k in summary['sensitive_legs']]}; written to {out}"
    )
    return 0 if summary["failed"] == 0 else 1


def summary_line(m: FlightMetrics, s: FlightMetrics) -> str:
    """Return the mission's line: the gain first, then P(detect) and whether it saturates."""
    saturated = m.detection_probability > 0.999 and s.detection_probability > 0.999
    note = " (both saturate at 1: compare the expected scans)" if saturated else ""
    return (
        f"mission: expected detecting scans {m.expected_detections:.3g} against "
        f"{s.expected_detections:.3g} flying the straight route; {m.mission_time_s:.0f} s, "
        f"{m.path_length_km:.1f} km, {m.time_in_zones_s:.0f} s in zones; P(detect) "
        f"{m.detection_probability:.3g} (straight {s.detection_probability:.3g}){note}"
    )
