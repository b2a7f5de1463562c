"""The mission-file commands: ``lowobs mission export`` and ``lowobs mission import``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from service.cli.inputs import read_plan_file


def add_file_commands(
    mission_commands: argparse._SubParsersAction[argparse.ArgumentParser],
) -> None:
    """Add ``mission export`` and ``mission import`` to the ``lowobs`` command."""
    export = mission_commands.add_parser("export", help="export a plan as a mission file")
    export.add_argument("plan_json", metavar="PLAN_JSON")
    export.add_argument("--format", choices=["wpl", "plan", "geojson", "kml", "png"], required=True)
    export.add_argument("-o", "--output", metavar="FILE", help="default: standard output")
    export.add_argument("--profile", choices=["ardupilot", "px4"], default="ardupilot")
    export.add_argument("--tolerance-m", type=float, default=100.0)
    export.set_defaults(handler=_export)
    imported = mission_commands.add_parser(
        "import", help="a route from a .plan, WPL or KML file as a scenario (then: lowobs plan)"
    )
    imported.add_argument("route_file", metavar="FILE", help=".plan, .waypoints/.txt or .kml")
    imported.add_argument("--format", choices=["plan", "wpl", "kml"], help="default: by suffix")
    imported.add_argument(
        "--base", default="sitl",
        help="scenario (built-in name or JSON path) giving the radars, vehicle and solver",
    )  # fmt: skip
    imported.add_argument("--name", help="the new scenario's name")
    imported.add_argument("--placemark", help="KML: the path to take when there are several")
    imported.add_argument("-o", "--output", metavar="FILE.json", help="default: standard output")
    imported.set_defaults(handler=_import)


def _export(args: argparse.Namespace) -> int:
    from service.mavlink.conversion import ConversionError, ConversionOptions, convert_plan
    from service.mavlink.files import export_text

    try:
        plan = read_plan_file(args.plan_json)
        conversion = convert_plan(plan, ConversionOptions(args.profile, args.tolerance_m))
    except (ConversionError, ValueError) as exc:
        print(f"lowobs mission export: {exc}", file=sys.stderr)
        return 2
    if args.format == "png":
        from planner.plots import plot_flight

        if not args.output:
            print("lowobs mission export: --format png needs -o FILE.png", file=sys.stderr)
            return 2
        plot_flight(plan.scenario, plan.track(), Path(args.output))
        return 0
    text = export_text(plan, conversion, args.format)
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0


def _import(args: argparse.Namespace) -> int:
    """``lowobs mission import FILE``: a .plan, WPL or KML route as a scenario over a base one."""
    from pydantic import ValidationError

    from planner.scenario import load_scenario
    from service.mavlink.route_import import RouteImportError, format_of, import_scenario

    try:
        fmt = args.format or format_of(args.route_file)
        text = Path(args.route_file).read_text(encoding="utf-8")
        scenario, notes = import_scenario(
            text, fmt, load_scenario(args.base), args.name, args.placemark
        )
    except (RouteImportError, ValidationError, OSError) as exc:
        print(f"lowobs mission import: {exc}", file=sys.stderr)
        return 2
    for note in notes:
        print(f"lowobs mission import: {note}", file=sys.stderr)
    text = scenario.model_dump_json(indent=2, exclude_defaults=True) + "\n"
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0
