"""The service's processes: ``lowobs serve``, ``lowobs mock-vehicle``, ``lowobs db upgrade``.

The one place in ``service`` that starts the mock vehicle (``mock-vehicle``, ``serve
--demo-vehicle``): the exception the import contracts name.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from service.cli.inputs import signing_key_from

if TYPE_CHECKING:
    from service.settings import Settings


def add_server_commands(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``mock-vehicle``, ``serve`` and ``db upgrade`` to the ``lowobs`` command."""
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
    with MockVehicle(args.connection, config, signing_key_from(args.signing_passphrase)) as vehicle:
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
    print(serve_banner(f"http://{args.host}:{port}", settings, args.demo_vehicle), flush=True)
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


def serve_banner(base: str, settings: Settings, demo_port: int | None) -> str:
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
