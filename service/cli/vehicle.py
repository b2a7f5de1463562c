"""The commands that talk to a vehicle: upload, fly, and a vehicle's mission.

``lowobs upload``, ``lowobs fly`` and ``lowobs mission download|clear|set-current|watch``: bad
input exits 2, a vehicle that fails or is absent 1 (:func:`on_link`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

from service.cli.inputs import read_plan_file, signing_key_from


def add_vehicle_commands(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``upload`` and ``fly`` to the ``lowobs`` command."""
    upload = commands.add_parser("upload", help="upload a plan to a vehicle over MAVLink")
    upload.add_argument("plan_json", metavar="PLAN_JSON", help="what `lowobs plan --json` wrote")
    mission_arguments(upload, "upload")
    upload.add_argument("--verify", action="store_true", help="read the mission back and compare")
    upload.add_argument("--start", action="store_true", help="start the mission after upload")
    upload.add_argument(
        "--restart", action="store_true",
        help="with --start: restart the mission of a vehicle already flying one (else refused)",
    )  # fmt: skip
    upload.add_argument(
        "--arm", action="store_true",
        help="arm the vehicle after the start (a mission that takes off needs it)",
    )  # fmt: skip
    upload.add_argument(
        "--no-geofence", dest="geofence", action="store_false",
        help="do not upload the exclusion circles (FENCE) and rally point (RALLY)",
    )  # fmt: skip
    upload.add_argument(
        "--no-restore", dest="restore", action="store_false",
        help="do not read the vehicle's mission first to put it back if the new one fails",
    )  # fmt: skip
    upload.set_defaults(handler=_upload)

    flight = commands.add_parser(
        "fly", help="plan, upload and start a mission, then re-plan it from timed updates"
    )
    flight.add_argument("scenario", help="fig7, fig8, fig9 or a scenario JSON file")
    mission_arguments(flight, "fly")
    flight.add_argument(
        "--updates", metavar="FILE",
        help='timed updates: {"updates": [{"at_s": 900, "update": {"add_radars": [...]}}]}',
    )  # fmt: skip
    flight.add_argument(
        "--lead-floor-s", type=float, default=30.0,
        help="the shortest mission time from an update to its handover (default 30 s)",
    )  # fmt: skip
    flight.add_argument(
        "--until-s", type=float, default=None,
        help="stop following at this plan time (default: once the final loiter is reached)",
    )  # fmt: skip
    flight.set_defaults(handler=_fly)


def add_mission_verbs(
    mission_commands: argparse._SubParsersAction[argparse.ArgumentParser],
) -> None:
    """Add ``mission download|clear|set-current|watch`` (a vehicle's mission) to ``lowobs``."""
    for verb, text in (
        ("download", "read a vehicle's mission back (QGC WPL 110)"),
        ("clear", "delete a vehicle's mission"),
        ("set-current", "make item SEQ the vehicle's current one"),
        ("watch", "print mode, position, speeds and current item once a second"),
    ):
        command = mission_commands.add_parser(verb, help=text)
        if verb == "set-current":
            command.add_argument("seq", type=int, metavar="SEQ")
        command.add_argument("connection", metavar="CONNECTION", help="pymavlink connection string")
        command.add_argument("--signing-passphrase")
        command.add_argument("--heartbeat-timeout-s", type=float, default=10.0)
        if verb in ("download", "clear"):
            kinds = ["mission", "fence", "rally"]
            command.add_argument("--mission-type", choices=kinds, default="mission")
        if verb == "download":
            command.add_argument("-o", "--output", metavar="FILE", help="default: standard output")
        if verb == "watch":
            command.add_argument("--period-s", type=float, default=1.0)
            command.add_argument("--count", type=int, default=None, help="default: until Ctrl-C")
            command.add_argument("--json", action="store_true", help="one JSON object per line")
        command.set_defaults(handler=_on_vehicle)


def _upload(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from service.mavlink.upload import UploadRequest, upload_plan

    def uploaded() -> int:
        plan = read_plan_file(args.plan_json)
        request = UploadRequest(
            connection=args.connection, profile=args.profile, tolerance_m=args.tolerance_m,
            verify=args.verify, start=args.start, arm=args.arm, geofence=args.geofence,
            wind=args.wind, key=signing_key_from(args.signing_passphrase),
            restore_on_failure=args.restore, restart=args.restart,
            check_envelope=args.envelope_check,
        )  # fmt: skip
        with tqdm(desc="mission", unit="item") as bar:

            def progress(stage: str, done: int, total: int) -> None:
                if bar.desc != stage:  # one bar, its count restarted for each transfer
                    bar.set_description(stage, refresh=False)
                bar.total = total
                bar.n = done
                bar.refresh()

            outcome = upload_plan(plan, request, progress)
        print(json.dumps(outcome.to_json(), indent=2))
        return 0

    # A plan, connection string or option that is wrong (ConversionError, ValidationError,
    # ConnectionStringError: ValueErrors naming the field) exits 2.
    return on_link("lowobs upload", args.connection, uploaded)


def _fly(args: argparse.Namespace) -> int:
    """``lowobs fly``: plan, upload and start, then re-plan from timed updates as it flies."""
    from pydantic import ValidationError

    from planner import load_scenario, plan
    from service.live.fly import ScheduleError, UpdateSchedule, fly, read_schedule
    from service.live.records import HandoverLead, ReplanRecord
    from service.mavlink.upload import UploadRequest

    try:
        scenario = load_scenario(args.scenario)
        schedule = read_schedule(Path(args.updates)) if args.updates else UpdateSchedule(updates=[])
        request = UploadRequest(
            connection=args.connection, profile=args.profile, tolerance_m=args.tolerance_m,
            verify=True, start=True, arm=scenario.ends.takeoff, wind=args.wind,
            key=signing_key_from(args.signing_passphrase), check_envelope=args.envelope_check,
        )  # fmt: skip
    except (FileNotFoundError, ValidationError, ScheduleError, ValueError) as exc:
        print(f"lowobs fly: {exc}", file=sys.stderr)
        return 2
    print(f"planning {scenario.name}", file=sys.stderr)
    mission = plan(scenario)
    if not mission.succeeded:
        print(
            f"lowobs fly: the plan has failed legs {mission.to_document().statuses}",
            file=sys.stderr,
        )
        return 1

    def said(record: ReplanRecord) -> None:
        print(record.line(), flush=True)

    def flown() -> int:
        report = fly(
            mission.to_document(), request, schedule, args.until_s,
            HandoverLead(floor_s=args.lead_floor_s), said,
        )  # fmt: skip
        print(json.dumps(report.to_json(), indent=2))
        return 0

    return on_link("lowobs fly", args.connection, flown)


def _on_vehicle(args: argparse.Namespace) -> int:
    """``lowobs mission download|clear|set-current|watch``: one verb on a vehicle."""
    from service.mavlink.files import to_wpl
    from service.mavlink.vehicle import (
        MISSION_TYPES,
        VehicleTarget,
        clear_mission,
        download_mission,
        set_current_item,
        watch_vehicle,
    )

    what = f"lowobs mission {args.mission_command}"
    target = VehicleTarget(
        args.connection, signing_key_from(args.signing_passphrase), args.heartbeat_timeout_s
    )

    def verb() -> int:
        if args.mission_command == "download":
            text = to_wpl(download_mission(target, MISSION_TYPES[args.mission_type]))
            if args.output:
                Path(args.output).write_text(text, encoding="utf-8")
            else:
                sys.stdout.write(text)
        elif args.mission_command == "clear":
            clear_mission(target, MISSION_TYPES[args.mission_type])
        elif args.mission_command == "set-current":
            set_current_item(target, args.seq)
        else:
            with watch_vehicle(target) as watcher:
                try:
                    for state in watcher.states(args.period_s, args.count):
                        line = json.dumps(state.to_json()) if args.json else state.line()
                        print(line, flush=True)
                except KeyboardInterrupt:
                    pass
        return 0

    return on_link(what, args.connection, verb)


def on_link(what: str, connection: str, action: Callable[[], int]) -> int:
    """Run ``action`` on a vehicle; bad input exits 2, a vehicle that fails or is absent 1."""
    from service.mavlink.link import MavlinkError

    try:
        return action()
    except ValueError as exc:  # a bad connection string, plan or option (each names itself)
        print(f"{what}: {exc}", file=sys.stderr)
        return 2
    except MavlinkError as exc:
        print(f"{what}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # refused TCP, a missing serial device, ...
        print(f"{what}: cannot open {connection!r}: {exc}", file=sys.stderr)
        return 1


def mission_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
    """Add the options of a command that sends a mission to a vehicle (``upload``, ``fly``)."""
    parser.add_argument("--connection", required=True, help="pymavlink connection string")
    parser.add_argument("--profile", choices=["ardupilot", "px4"], default="ardupilot")
    parser.add_argument("--tolerance-m", type=float, default=100.0, help="decimation tolerance")
    parser.add_argument(
        "--no-wind", dest="wind", action="store_false",
        help="command airspeeds for still air, not for the wind the vehicle reports",
    )  # fmt: skip
    parser.add_argument(
        "--no-envelope-check", dest="envelope_check", action="store_false",
        help=f"{verb} even if the vehicle's airspeed or roll limits cannot fly the plan",
    )  # fmt: skip
    parser.add_argument(
        "--signing-passphrase", help="MAVLink 2 signing (or env LOWOBS_SIGNING_PASSPHRASE)"
    )
