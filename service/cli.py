"""The ``lowobs`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path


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

    from planner.mission import plan_mission
    from planner.scenario import load_scenario

    try:
        scenario = load_scenario(args.scenario)
        if args.guidance:
            scenario = scenario.model_validate({**scenario.model_dump(), "guidance": args.guidance})
    except (FileNotFoundError, ValidationError, ValueError) as exc:
        print(f"lowobs plan: {exc}", file=sys.stderr)
        return 2
    with tqdm(desc=f"planning {scenario.name}", unit="solve") as bar:

        def progress(what: str) -> None:
            bar.set_postfix_str(what)
            bar.update(1)

        plan = plan_mission(scenario, progress)
    for leg in plan.legs:
        m = leg.metrics
        print(
            f"leg {leg.index + 1}: {leg.status} ({leg.ipopt_status}, {leg.iterations} it, "
            f"{leg.solve_time_s:.2f} s) T={leg.final_time_s:.0f} s, P(detect)="
            f"{m.detection_probability:.3g}, expected detections {m.expected_detections:.3g}"
        )
    m, s = plan.metrics, plan.straight_line_metrics
    print(
        f"mission: {m.mission_time_s:.0f} s, {m.path_length_km:.1f} km, P(detect) "
        f"{m.detection_probability:.3g} (straight route {s.detection_probability:.3g}), "
        f"expected detections {m.expected_detections:.3g} (straight {s.expected_detections:.3g})"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(plan.to_json()) + "\n", encoding="utf-8")
    if args.plot:
        from planner.plots import plot_mission

        plot_mission(plan, Path(args.plot))
    return 0 if plan.succeeded else 1


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of the ``lowobs`` command."""
    parser = argparse.ArgumentParser(
        prog="lowobs", description="Low-observable trajectory planning"
    )
    commands = parser.add_subparsers(dest="command", required=True)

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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lowobs`` console script."""
    args = build_parser().parse_args(argv)
    code: int = args.handler(args)
    return code


if __name__ == "__main__":
    sys.exit(main())
