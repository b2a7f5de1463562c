"""The ``lowobs`` command line: the composition root, the one module that may import every part."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from planner.document import PlanDocument
    from planner.evaluation import FlightMetrics
    from service.settings import Settings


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
    print(_summary(mission.metrics, mission.straight_line_metrics))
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


def _summary(m: FlightMetrics, s: FlightMetrics) -> str:
    """Return the mission's line: the gain first, then P(detect) and whether it saturates."""
    saturated = m.detection_probability > 0.999 and s.detection_probability > 0.999
    note = " (both saturate at 1: compare the expected scans)" if saturated else ""
    return (
        f"mission: expected detecting scans {m.expected_detections:.3g} against "
        f"{s.expected_detections:.3g} flying the straight route; {m.mission_time_s:.0f} s, "
        f"{m.path_length_km:.1f} km, {m.time_in_zones_s:.0f} s in zones; P(detect) "
        f"{m.detection_probability:.3g} (straight {s.detection_probability:.3g}){note}"
    )


def _read_plan(path: str) -> PlanDocument:
    from service.mavlink.conversion import ConversionError, read_plan

    try:
        document = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ConversionError(f"PLAN_JSON: cannot read {path!r} as JSON ({exc})") from exc
    if not isinstance(document, dict):
        raise ConversionError(f"PLAN_JSON: got a {type(document).__name__}, expected an object")
    return read_plan(document)


def _signing_key(passphrase: str | None) -> bytes | None:
    """Return the signing key of ``--signing-passphrase``, else of ``LOWOBS_SIGNING_PASSPHRASE``."""
    from service.mavlink.link import signing_key
    from service.settings import Settings

    return signing_key(passphrase) if passphrase else Settings().signing_key()


def _upload(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from service.mavlink.upload import UploadRequest, upload_plan

    def uploaded() -> int:
        plan = _read_plan(args.plan_json)
        request = UploadRequest(
            connection=args.connection, profile=args.profile, tolerance_m=args.tolerance_m,
            verify=args.verify, start=args.start, arm=args.arm, geofence=args.geofence,
            wind=args.wind, key=_signing_key(args.signing_passphrase),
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
    return _on_link("lowobs upload", args.connection, uploaded)


def _on_link(what: str, connection: str, action: Callable[[], int]) -> int:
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


def _mission_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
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
            key=_signing_key(args.signing_passphrase), check_envelope=args.envelope_check,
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

    return _on_link("lowobs fly", args.connection, flown)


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
        args.connection, _signing_key(args.signing_passphrase), args.heartbeat_timeout_s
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

    return _on_link(what, args.connection, verb)


def _export(args: argparse.Namespace) -> int:
    from service.mavlink.conversion import ConversionError, ConversionOptions, convert_plan
    from service.mavlink.files import export_text

    try:
        plan = _read_plan(args.plan_json)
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


def _mock_vehicle(args: argparse.Namespace) -> int:
    import signal
    import threading

    from sitl_mock.vehicle import MockVehicle, VehicleConfig

    config = VehicleConfig(
        autopilot=args.autopilot, capacity=args.capacity, time_scale=args.time_scale,
        max_bank_deg=args.max_bank_deg,
    )  # fmt: skip
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    with MockVehicle(args.connection, config, _signing_key(args.signing_passphrase)) as vehicle:
        print(
            f"mock {args.autopilot} vehicle on {args.connection} (time x{args.time_scale}); "
            "Ctrl-C to stop",
            flush=True,
        )
        try:
            while not done.wait(0.5):
                if args.exit_when_complete and vehicle.finished:
                    break
        except KeyboardInterrupt:
            pass
        if args.record:
            vehicle.write_track(Path(args.record))
    return 0


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from service.api.app import create_app
    from service.settings import Settings

    settings = Settings()
    port = args.port or settings.port
    vehicle = None
    if args.demo_vehicle:
        # A mock vehicle beside the service, on its allowlist: plan and upload out of the box.
        from sitl_mock.vehicle import MockVehicle, VehicleConfig

        vehicle = MockVehicle(
            f"udpin:127.0.0.1:{args.demo_vehicle}", VehicleConfig(time_scale=20.0)
        ).start()
        demo = f"udpout:127.0.0.1:{args.demo_vehicle}"
        settings = settings.model_copy(
            update={"upload_allowlist": [*settings.upload_allowlist, demo]}
        )
    from service.store import StoreIntegrityError

    try:
        app = create_app(settings)
    except StoreIntegrityError as exc:
        print(f"lowobs serve: {exc}", file=sys.stderr)
        if vehicle is not None:
            vehicle.stop()
        return 2
    print(_serve_banner(f"http://{args.host}:{port}", settings, args.demo_vehicle), flush=True)
    try:
        uvicorn.run(app, host=args.host, port=port, log_level="warning")
    finally:
        if vehicle is not None:
            vehicle.stop()
    return 0


def _db_upgrade(args: argparse.Namespace) -> int:
    """Migrate the store the settings name and say to which schema."""
    from service.settings import Settings
    from service.store import StoreIntegrityError, open_store

    settings = Settings()
    url = settings.database_url.get_secret_value() if settings.database_url else None
    try:
        store = open_store(url, settings.database_path, settings.new_store)
    except StoreIntegrityError as exc:
        print(f"lowobs db upgrade: {exc}", file=sys.stderr)
        return 2
    try:
        print(f"lowobs db upgrade: {store.describe()}")
    finally:
        store.close()
    return 0


def _serve_banner(base: str, settings: Settings, demo_port: int | None) -> str:
    """Return what ``lowobs serve`` prints: where it is, and the exact next commands."""
    auth = '-H "Authorization: Bearer $LOWOBS_API_TOKEN"'
    lines = [
        f"lowobs serving on {base} (data in {settings.data_dir}); API docs: {base}/docs",
        f"  operator map: open {base}/ in a browser (it asks for the token once per tab)",
        f"  built-in scenarios: curl {auth} {base}/v1/scenarios",
    ]
    if not settings.api_token:
        lines.append(
            "  LOWOBS_API_TOKEN is not set: every /v1 request will answer 401; set it and restart"
        )
    lines += [
        "  plan fig7:",
        f"    ID=$(curl -s {auth} {base}/v1/scenarios/fig7 | curl -s -X POST {auth}"
        f" -H 'Content-Type: application/json' --data-binary @- {base}/v1/plans"
        " | python3 -c 'import json, sys; print(json.load(sys.stdin)[\"id\"])')",
        f"    curl -s {auth} {base}/v1/plans/$ID?include_result=false",
    ]
    if demo_port is not None:
        lines += [
            f"  upload it to the demo vehicle (mock ArduPilot on udpin:127.0.0.1:{demo_port},"
            " on the allowlist), verify and start:",
            f"    curl -s -X POST {auth} -H 'Content-Type: application/json' --data"
            f' \'{{"connection": "udpout:127.0.0.1:{demo_port}", "start": true}}\''
            f" {base}/v1/plans/$ID/uploads",
        ]
    elif not settings.upload_allowlist:
        lines.append(
            "  uploads: LOWOBS_UPLOAD_ALLOWLIST is empty, so every upload answers 403"
            " (or run with --demo-vehicle)"
        )
    else:
        lines.append(f"  uploads may go to: {', '.join(settings.upload_allowlist)}")
    return "\n".join(lines)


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

    upload = commands.add_parser("upload", help="upload a plan to a vehicle over MAVLink")
    upload.add_argument("plan_json", metavar="PLAN_JSON", help="what `lowobs plan --json` wrote")
    _mission_arguments(upload, "upload")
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
    _mission_arguments(flight, "fly")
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

    mission = commands.add_parser("mission", help="mission files")
    mission_commands = mission.add_subparsers(dest="mission_command", required=True)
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

    mock = commands.add_parser("mock-vehicle", help="run the mock MAVLink vehicle")
    mock.add_argument("--connection", required=True, help="e.g. udpin:0.0.0.0:14550")
    mock.add_argument("--autopilot", choices=["ardupilot", "px4"], default="ardupilot")
    mock.add_argument("--time-scale", type=float, default=1.0, help="sim seconds per wall second")
    mock.add_argument("--capacity", type=int, default=724, help="most items it stores")
    mock.add_argument("--max-bank-deg", type=float, default=60.0)
    mock.add_argument("--record", metavar="FILE.json", help="write the flown track here on exit")
    mock.add_argument("--exit-when-complete", action="store_true")
    mock.add_argument("--signing-passphrase")
    mock.set_defaults(handler=_mock_vehicle)

    serve = commands.add_parser("serve", help="run the HTTP API (uvicorn)")
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument(
        "--port", type=int, default=None,
        help="default: $LOWOBS_PORT or 8080",
    )  # fmt: skip
    serve.add_argument(
        "--demo-vehicle", type=int, nargs="?", const=14550, default=None, metavar="UDP_PORT",
        help="start a mock ArduPilot vehicle on 127.0.0.1:UDP_PORT (14550) beside the service "
        "and put it on the upload allowlist",
    )  # fmt: skip
    serve.set_defaults(handler=_serve)

    database = commands.add_parser("db", help="the store's schema")
    database_commands = database.add_subparsers(dest="db_command", required=True)
    upgrade = database_commands.add_parser(
        "upgrade", help="migrate the store ($LOWOBS_DATABASE_URL, else the data directory's "
        "SQLite file) to this lowobs's schema, as a start-up would",
    )  # fmt: skip
    upgrade.set_defaults(handler=_db_upgrade)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lowobs`` console script."""
    args = build_parser().parse_args(argv)
    code: int = args.handler(args)
    return code


if __name__ == "__main__":
    sys.exit(main())
