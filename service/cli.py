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
    with tqdm(total=len(datasets()), desc="training guidance networks", unit="net") as bar:

        def progress(key: str) -> None:
            bar.set_postfix_str(key)
            bar.update(1)

        document = train_all(config, progress=progress)
    write_weights(document, out)
    print(f"wrote {out} ({document['trained_with']['seconds']} s)", file=sys.stderr)
    return 0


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
    fit.set_defaults(handler=_guidance_fit)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lowobs`` console script."""
    args = build_parser().parse_args(argv)
    code: int = args.handler(args)
    return code


if __name__ == "__main__":
    sys.exit(main())
