"""The ``lowobs`` command line: the composition root, the one part that may import every other.

One module per kind of command: :mod:`~service.cli.planning` (guidance models, plans, batch
studies), :mod:`~service.cli.vehicle` (uploads, live flights, a vehicle's mission),
:mod:`~service.cli.files` (mission files out and routes in), :mod:`~service.cli.servers` (the
HTTP service, the mock vehicle, the store's schema); :mod:`~service.cli.inputs` reads what they
share (a plan file, the signing key).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from service.cli.files import add_file_commands
from service.cli.planning import add_planning_commands
from service.cli.servers import add_server_commands
from service.cli.vehicle import add_mission_verbs, add_vehicle_commands


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of the ``lowobs`` command."""
    parser = argparse.ArgumentParser(
        prog="lowobs", description="Low-observable trajectory planning"
    )
    commands = parser.add_subparsers(dest="command", required=True)
    add_planning_commands(commands)
    add_vehicle_commands(commands)
    mission = commands.add_parser("mission", help="mission files")
    mission_commands = mission.add_subparsers(dest="mission_command", required=True)
    add_file_commands(mission_commands)
    add_mission_verbs(mission_commands)
    add_server_commands(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lowobs`` console script."""
    args = build_parser().parse_args(argv)
    code: int = args.handler(args)
    return code
