"""Issue 12's attacks, each reproduced: the service must not be talked into them.

Each test is the attack as it was found; it failed before the fix it guards.
"""

from __future__ import annotations

import os
import sqlite3
import stat
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import matplotlib.image
import pytest
from fastapi import HTTPException
from pydantic import SecretStr, ValidationError

from planner.mission import MissionPlan
from planner.plots import plot_flight
from planner.scenario import Scenario, load_scenario
from service.api.app import create_app
from service.api.deps import require_allowed
from service.jobs import PlanningPool, QueueFullError
from service.mavlink.connection import Connection, ConnectionStringError
from service.mavlink.conversion import convert_plan
from service.mavlink.dialect import mavlink
from service.mavlink.items import straight_line_items
from service.mavlink.link import Heartbeat, LinkTimeoutError, MavlinkLink, signing_key
from service.mavlink.protocol import (
    MissionClient,
    MissionTimeoutError,
    VerificationError,
    compare_missions,
)
from service.mavlink.upload import MissionActiveError, UploadRequest, upload_plan
from service.settings import Settings
from service.store import (
    FINAL_JOB_STATUSES,
    SCHEMA_VERSION,
    SQLiteStore,
    Store,
    StoreIntegrityError,
)
from service.store.sqlite import _SCHEMA
from service.upload_jobs import UploadQueue, VehicleBusyError
from service.workers import SOLVER_OUTPUT_BYTES
from sitl_mock.lossy_link import LossModel, LossyRelay
from sitl_mock.vehicle import MockVehicle, VehicleConfig
from tests.conftest import NO_AUTH, InProcessClient, free_udp_port


def _program(folder: Path) -> tuple[Path, Path]:
    """An executable whose path has /bin/ in it (pymavlink runs those), and what it would touch."""
    marker = folder / "ran"
    program = folder / "x" / "bin" / "pwn"
    program.parent.mkdir(parents=True)
    program.write_text(f"#!/bin/sh\ntouch {marker}\n")
    program.chmod(program.stat().st_mode | stat.S_IXUSR)
    return program, marker


def test_a_connection_string_cannot_run_a_program(tmp_path: Path) -> None:
    """1: ``/dev/../tmp/x/bin/pwn`` was accepted, and pymavlink executes such a path."""
    program, marker = _program(tmp_path)
    attack = f"/dev/..{program}"
    with pytest.raises(ConnectionStringError, match="not a serial device under /dev"):
        Connection.parse(attack)
    with pytest.raises(ConnectionStringError):
        MavlinkLink(attack)
    with pytest.raises(ValidationError, match="not a serial device under /dev"):
        Settings(upload_allowlist=[attack])  # refused at start-up, not only at upload
    assert not marker.exists()


def test_a_regular_file_under_dev_is_not_a_serial_port(tmp_path: Path) -> None:
    """1: /dev/shm is writable by anyone; a program there stays a file lowobs will not open."""
    shm = Path("/dev/shm")
    if not shm.is_dir() or not os.access(shm, os.W_OK):
        pytest.skip("no writable /dev/shm here")
    folder = shm / f"lowobs-test-{os.getpid()}"
    try:
        program, marker = _program(folder)
        for check in (Connection.parse, MavlinkLink):
            with pytest.raises(ConnectionStringError, match="not a serial device"):
                check(str(program))
        assert not marker.exists()
    finally:
        for path in sorted(folder.rglob("*"), reverse=True):
            path.unlink() if path.is_file() else path.rmdir()
        folder.rmdir()


@pytest.mark.parametrize(
    ("given", "normal"),
    [
        ("udp:127.0.0.1:14550", "udpin:127.0.0.1:14550"),
        ("udpout:127.0.0.1:014550", "udpout:127.0.0.1:14550"),
        ("tcp:Vehicle-1.Local:5760", "tcp:vehicle-1.local:5760"),
        ("tcp:x:5760", "tcp:x:5760"),  # a one-letter host name is a name, not a number
        ("/dev/ttyUSB0", "/dev/ttyUSB0,57600"),
        ("/dev/./ttyUSB0,115200", "/dev/ttyUSB0,115200"),
    ],
)
def test_connections_have_one_normal_form(given: str, normal: str) -> None:
    assert str(Connection.parse(given)) == normal


@pytest.mark.parametrize(
    "attack",
    [
        "udpout:127.1:14550",  # inet_aton's short form of 127.0.0.1: one address, one spelling
        "udpout:2130706433:14550",
        "udpout:0x7f.1:14550",
        "udpbcast:255.255.255.255:14550",  # a mission broadcast to anyone
        "udpout:127.0.0.1:0",
        "udpout:127.0.0.1:65536",
        "flight.tlog",  # pymavlink would replay a log file as a vehicle
        "udpout:127.0.0.1:14550 ",
        "tcp:-bad-:5760",
    ],
)
def test_connection_kinds_lowobs_does_not_support_are_refused(attack: str) -> None:
    with pytest.raises(ConnectionStringError, match="connection: got"):
        Connection.parse(attack)


def test_the_allowlist_is_compared_in_the_normal_form_and_never_echoes_100_kb() -> None:
    settings = Settings(upload_allowlist=["udp:127.0.0.1:14550", "udpout:10.0.0.2:14550"])
    assert settings.upload_allowlist == ["udpin:127.0.0.1:14550", "udpout:10.0.0.2:14550"]
    assert require_allowed("udpin:127.0.0.1:014550", settings) == "udpin:127.0.0.1:14550"
    with pytest.raises(HTTPException) as refused:
        require_allowed("udpout:10.0.0.3:14550", settings)
    assert refused.value.status_code == 403
    with pytest.raises(HTTPException) as long:
        require_allowed("udpout:" + "a" * 100_000 + ":14550", settings)
    assert long.value.status_code == 422 and len(str(long.value.detail)) < 400
    assert "(100013 chars)" in str(long.value.detail)


def test_forged_replies_from_another_address_are_not_believed() -> None:
    """2: an upload to an address where nothing listens took a forger's HEARTBEAT for the vehicle.

    The forger sends a vehicle's HEARTBEAT to the upload's own port, from another socket on the
    same host; the link must keep waiting for the address it dialled.
    """
    silent = free_udp_port()  # nothing listens there
    with MavlinkLink(f"udpout:127.0.0.1:{silent}") as link:
        own_port = link._conn.port.getsockname()[1]
        assert link._conn.port.getsockname()[0] == "127.0.0.1"  # bound to loopback, not 0.0.0.0
        vehicle = Heartbeat(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
        stop = threading.Event()
        with MavlinkLink(f"udpout:127.0.0.1:{own_port}", source_system=1, source_component=1,
                         heartbeat=vehicle) as forger:  # fmt: skip

            def forge() -> None:
                while not stop.wait(0.05):
                    forger.send("heartbeat", vehicle.mav_type, vehicle.autopilot, 0, 0, 0)

            thread = threading.Thread(target=forge, daemon=True)
            thread.start()
            try:
                with pytest.raises(LinkTimeoutError, match=r"no HEARTBEAT within 1\.5 s"):
                    link.wait_heartbeat(1.5)
            finally:
                stop.set()
                thread.join()


def test_two_uploads_to_one_vehicle_are_one_at_a_time(
    fig7_plan: MissionPlan, fig8_plan: MissionPlan, tmp_path: Path
) -> None:
    """3: two uploads at once left the vehicle holding a blend (28 fig7 + 7 fig8 items).

    Eight submissions to one vehicle at the same instant: one is taken, seven are refused with
    its id, and the vehicle holds exactly the one taken.
    """
    port = free_udp_port()
    connection = f"udpout:127.0.0.1:{port}"
    store = SQLiteStore(tmp_path / "store.sqlite3")
    queue = UploadQueue(store)
    job = store.create_job({})
    plans = [fig7_plan.to_document(), fig8_plan.to_document()] * 4
    barrier = threading.Barrier(len(plans))
    taken: list[tuple[str, int]] = []
    refused: list[VehicleBusyError] = []

    def submit(index: int) -> None:
        barrier.wait()
        try:
            upload = queue.submit(job.id, plans[index], UploadRequest(connection, verify=True))
            taken.append((upload.id, index))
        except VehicleBusyError as exc:
            refused.append(exc)

    with MockVehicle(f"udpin:127.0.0.1:{port}", VehicleConfig()) as vehicle:
        threads = [threading.Thread(target=submit, args=(i,)) for i in range(len(plans))]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        assert len(taken) == 1 and len(refused) == len(plans) - 1
        upload_id, index = taken[0]
        assert {exc.upload_id for exc in refused} == {upload_id}
        deadline = time.monotonic() + 60
        while queue.active_upload(connection) and time.monotonic() < deadline:
            time.sleep(0.05)
        record = store.get_upload(upload_id)
        assert record is not None and record.status == "succeeded", record
        expected = convert_plan(plans[index]).items
        assert compare_missions(expected, vehicle.mission) == []  # as stored, not read back
    queue.shutdown()


def _change_item_once(seq: int) -> Callable[[bytes], bytes]:
    """A relay's tamper: the first MISSION_ITEM_INT ``seq`` arrives 50 m higher, CRC made good."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    done = threading.Event()

    def tamper(data: bytes) -> bytes:
        messages = parser.parse_buffer(data) or []
        if done.is_set() or len(messages) != 1 or messages[0].get_type() != "MISSION_ITEM_INT":
            return data
        message = messages[0]
        if int(message.seq) != seq:
            return data
        done.set()
        message.z += 50.0
        encoder = mavlink.MAVLink(
            None, srcSystem=message.get_srcSystem(), srcComponent=message.get_srcComponent()
        )
        return bytes(message.pack(encoder))

    return tamper


def test_a_mission_that_fails_to_verify_gives_the_vehicle_its_old_one_back(
    fig7_plan: MissionPlan, fig8_plan: MissionPlan
) -> None:
    """3: with verify on, a failed upload had already replaced the vehicle's mission."""
    port = free_udp_port()
    with (
        MockVehicle(f"udpin:127.0.0.1:{port}", VehicleConfig()) as vehicle,
        LossyRelay(port, LossModel(0.0, 0.0, 0.0), tamper=_change_item_once(3)) as relay,
    ):
        first = upload_plan(fig7_plan.to_document(), UploadRequest(f"udpout:127.0.0.1:{port}"))
        held = list(vehicle.mission)
        request = UploadRequest(f"udpout:127.0.0.1:{relay.listen_port}", geofence=False)
        with pytest.raises(VerificationError, match=r"previous mission \(\d+ items\) was restored"):
            upload_plan(fig8_plan.to_document(), request)
        assert compare_missions(held, vehicle.mission, "ardupilot") == []
        assert len(held) == first.items


def _wait(condition: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


@pytest.fixture(scope="module")
def pool_store(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[PlanningPool, Store]]:
    """One planning pool (1 worker, 60 s limit) on its own SQLite store, for the pool's attacks."""
    store = SQLiteStore(tmp_path_factory.mktemp("pool") / "lowobs.sqlite3")
    pool = PlanningPool(store, workers=1, queue_size=4, time_limit_s=60.0)
    pool.start()
    try:
        yield pool, store
    finally:
        pool.shutdown()


def _job(pool: PlanningPool, store: Store, name: str) -> str:
    job = store.create_job(load_scenario(name).model_dump(mode="json"))
    pool.submit(job.id)
    return job.id


def _status(store: Store, job_id: str) -> str:
    job = store.get_job(job_id)
    return job.status if job else "missing"


def test_a_locked_store_pauses_planning_and_readiness_says_so(
    pool_store: tuple[PlanningPool, Store],
) -> None:
    """4: another process holding SQLite's write lock killed the pool's thread for good.

    Here the lock is held for 8 s (longer than SQLite's 5 s busy timeout) while a job runs: the
    pool reports the store error (``/readyz`` 503), keeps its thread, and when the lock goes the
    job finishes and the next one is planned.
    """
    pool, store = pool_store
    assert isinstance(store, SQLiteStore)
    first = _job(pool, store, "fig7")
    assert _wait(lambda: _status(store, first) == "running", 60)
    locker = sqlite3.connect(store.path, isolation_level=None, timeout=0)
    try:
        locker.execute("BEGIN EXCLUSIVE")
        assert _wait(lambda: pool.store_error is not None, 30), "no store error seen"
        assert not pool.ready and pool._thread.is_alive()
        time.sleep(2.0)
        assert pool._thread.is_alive()
    finally:
        locker.rollback()
        locker.close()
    assert _wait(lambda: _status(store, first) == "succeeded", 60), _status(store, first)
    assert pool.store_error is None and pool.ready
    second = _job(pool, store, "fig7")
    assert _wait(lambda: _status(store, second) == "succeeded", 60), _status(store, second)


def test_a_job_past_its_time_limit_is_timed_out_not_cancelled(
    pool_store: tuple[PlanningPool, Store],
) -> None:
    """10: a job that ran past the limit was reported 'cancelled', as if a person had."""
    pool, store = pool_store
    pool.time_limit_s = 2.0  # taken by the next dispatch
    try:
        job_id = _job(pool, store, "fig9")  # about 6 s of solves against the 2 s limit
        assert _wait(lambda: _status(store, job_id) in FINAL_JOB_STATUSES, 60)
    finally:
        pool.time_limit_s = 60.0
    job = store.get_job(job_id)
    assert job is not None and job.status == "timed_out", job
    assert job.error is not None and "time limit of 2 s exceeded" in job.error


def test_an_upload_with_start_does_not_restart_a_mission_in_flight(
    fig7_plan: MissionPlan,
) -> None:
    """5: ``start: true`` sent a vehicle flying its mission at seq 11 back to the first item."""
    port = free_udp_port()
    connection = f"udpout:127.0.0.1:{port}"
    with MockVehicle(f"udpin:127.0.0.1:{port}", VehicleConfig(time_scale=50.0)) as vehicle:
        plan = fig7_plan.to_document()
        upload_plan(plan, UploadRequest(connection, start=True))
        assert _wait(lambda: vehicle.current >= 4, 30)  # flying, some items along
        held = list(vehicle.mission)
        with pytest.raises(MissionActiveError, match="mode AUTO"):
            upload_plan(plan, UploadRequest(connection, start=True))
        assert vehicle.mission == held and vehicle.current >= 4  # nothing was sent
        # An explicit restart is allowed.
        upload_plan(plan, UploadRequest(connection, start=True, restart=True))
        assert _wait(lambda: vehicle.current <= 3, 5)


def test_pictures_drawn_at_once_from_many_threads_all_come_out(
    fig8_plan: MissionPlan, tmp_path: Path
) -> None:
    """6: 4 clients x 3 PNG exports at once: 6 of 12 failed (matplotlib is not thread-safe).

    And a radar named ``$\\frac$`` failed every time (mathtext). Twelve drawings from four
    threads, that radar among the labels: twelve whole PNGs.
    """
    radars = [fig8_plan.scenario.radars[0].model_copy(update={"name": "$\\frac$"})]
    scenario = fig8_plan.scenario.model_copy(
        update={"radars": radars + fig8_plan.scenario.radars[1:]}
    )
    errors: list[BaseException] = []
    barrier = threading.Barrier(4)

    def draw(client: int) -> None:
        barrier.wait()
        for k in range(3):
            try:
                plot_flight(scenario, fig8_plan.samples, tmp_path / f"{client}-{k}.png")
            except BaseException as exc:
                errors.append(exc)

    threads = [threading.Thread(target=draw, args=(c,)) for c in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert errors == []
    pictures = sorted(tmp_path.glob("*.png"))
    assert len(pictures) == 12
    for picture in pictures:
        image = matplotlib.image.imread(picture)
        assert image.shape[0] > 500 and image.shape[1] > 500


def test_names_are_drawn_as_written_and_log_axes_as_powers_of_ten() -> None:
    """6, the fix's own regression: turning mathtext off drew a radar named ``$\\frac$``, but
    it also drew every log axis's tick labels as their source (``$\\mathdefault{10^{-3}}$``,
    seen on the PND/signature panel). Names are escaped instead: the name is as wide as its
    characters drawn without mathtext, and a decade's label is a short power of ten.
    """
    import matplotlib.pyplot as plt

    from planner.rendering import literal, rendering

    with rendering():
        fig, ax = plt.subplots(figsize=(4, 3), dpi=100)
        ax.semilogy([0, 1], [1e-5, 1.0])
        name = ax.annotate(literal("$\\frac$"), (0.5, 1e-2))
        plain = ax.annotate("$\\frac$", (0.5, 1e-3), parse_math=False)
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
        widths = [t.get_window_extent(renderer).width for t in ax.get_yticklabels() if t.get_text()]
        drawn = name.get_window_extent(renderer).width
        expected = plain.get_window_extent(renderer).width
        plt.close(fig)
    assert widths and max(widths) < 40, widths  # "10^-3" as math; its source is ~150 px
    assert drawn == pytest.approx(expected, rel=0.2)


TOKEN = "hardening-token-0123456789"
READ_TOKEN = "hardening-read-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[InProcessClient]:
    settings = Settings(
        api_token=SecretStr(TOKEN), read_token=SecretStr(READ_TOKEN),
        data_dir=tmp_path_factory.mktemp("api"), workers=1, queue_size=2,
        upload_allowlist=["udpout:127.0.0.1:9"],
    )  # fmt: skip
    with InProcessClient(create_app(settings), headers=AUTH) as client:
        yield client


@pytest.mark.parametrize("number", ["NaN", "Infinity", "-Infinity", "1e400"])
def test_numbers_json_cannot_hold_are_a_422_naming_them(api: InProcessClient, number: str) -> None:
    """7: NaN, Infinity or 1e400 in a body gave a 500 while the 422 was written."""
    scenario = load_scenario("fig7").model_dump_json()
    body = scenario.replace('"altitude_km":12.0', f'"altitude_km":{number}')
    assert body != scenario
    headers = {**AUTH, "Content-Type": "application/json"}
    answer = api.request("POST", "/v1/plans", content=body, headers=headers)
    assert answer.status_code == 422, answer.text
    assert answer.json()["detail"].startswith(f"body: got {number}")
    ipopt = scenario.replace('"ipopt":{}', f'"ipopt":{{"tol":{number}}}')
    assert api.request("POST", "/v1/plans", content=ipopt, headers=headers).status_code == 422


def test_non_finite_ipopt_options_are_refused_by_the_model() -> None:
    """14: NaN and Inf IPOPT options were accepted, and read back as null."""
    document = load_scenario("fig7").model_dump(mode="json")
    document["solver"]["ipopt"] = {"tol": float("nan")}
    with pytest.raises(ValidationError, match=r"solver\.ipopt\.tol: got nan, expected a finite"):
        Scenario.model_validate(document)


def test_admission_is_one_step_under_simultaneous_requests(tmp_path: Path) -> None:
    """9: 60 simultaneous POSTs against a queue of 2 and 1 worker admitted 15 in one round."""
    store = SQLiteStore(tmp_path / "lowobs.sqlite3")
    pool = PlanningPool(store, workers=1, queue_size=2, time_limit_s=60.0)  # not started: idle
    barrier = threading.Barrier(60)
    admitted: list[str] = []
    refused: list[QueueFullError] = []

    def post() -> None:
        barrier.wait()
        try:
            with pool.admission():
                job = store.create_job({})
                pool.submit(job.id)
                admitted.append(job.id)
        except QueueFullError as exc:
            refused.append(exc)

    threads = [threading.Thread(target=post) for _ in range(60)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    # Room for 2 queued and 1 for the idle worker: 3, and only 3.
    assert len(admitted) == 3 and len(refused) == 57
    assert pool.depth() == (3, 0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            {"radars": [], "temporal": {"enabled": True}},
            r"temporal\.enabled: got true, no radar",
        ),
        (
            {"solver": {"order": 8, "smoothness": 1}},
            r"solver\.smoothness: got 1, expected >= 2",
        ),
    ],
)
def test_scenarios_the_transcription_would_reject_are_refused_naming_the_field(
    change: dict[str, Any], message: str
) -> None:
    """13: these passed validation and failed in the job ("operands could not be broadcast",
    "internal repeated knots"); a fuzz of 40 seeded solver settings found no other."""
    document = load_scenario("fig7").model_dump(mode="json")
    for key, value in change.items():
        document[key] = {**document[key], **value} if isinstance(value, dict) else value
    with pytest.raises(ValidationError, match=message):
        Scenario.model_validate(document)


def _filled_store(folder: Path, jobs: int = 108) -> list[str]:
    store = SQLiteStore(folder / "lowobs.sqlite3")
    ids = [store.create_job({"n": n}).id for n in range(jobs)]
    store.close()
    return ids


def test_a_deleted_or_emptied_store_stops_the_start_instead_of_starting_empty(
    tmp_path: Path,
) -> None:
    """12: truncated to 0 bytes or deleted, the store started empty: 108 jobs answered 404."""
    for damage in ("delete", "truncate"):
        folder = tmp_path / damage
        _filled_store(folder)
        database = folder / "lowobs.sqlite3"
        for suffix in ("", "-wal", "-shm"):
            side = database.with_name(database.name + suffix)
            if side.exists():
                side.unlink() if damage == "delete" or suffix else side.write_bytes(b"")
        with pytest.raises(StoreIntegrityError, match="restore it from a backup"):
            SQLiteStore(database)
        # The operator's word that it is gone for good starts an empty one.
        assert SQLiteStore(database, new_store=True).jobs_with_status("queued") == []


def test_a_damaged_store_is_refused_at_start_up(tmp_path: Path) -> None:
    """12: garbage in the middle of the file: it started, and 1 plan in 108 answered 500."""
    _filled_store(tmp_path)
    database = tmp_path / "lowobs.sqlite3"
    for side in ("-wal", "-shm"):
        assert not database.with_name(database.name + side).exists()  # checkpointed on close
    data = bytearray(database.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 4096] = os.urandom(4096)
    database.write_bytes(bytes(data))
    with pytest.raises(StoreIntegrityError, match="is damaged"):
        SQLiteStore(database)


def test_a_store_from_another_data_directory_or_a_newer_lowobs_is_refused(tmp_path: Path) -> None:
    _filled_store(tmp_path / "a", 3)
    _filled_store(tmp_path / "b", 3)
    (tmp_path / "a" / "lowobs.sqlite3").replace(tmp_path / "b" / "lowobs.sqlite3")
    with pytest.raises(StoreIntegrityError, match="another data directory's database"):
        SQLiteStore(tmp_path / "b" / "lowobs.sqlite3")
    newer = tmp_path / "c"
    _filled_store(newer, 1)
    with sqlite3.connect(newer / "lowobs.sqlite3") as db:
        db.execute(f"PRAGMA user_version={SCHEMA_VERSION + 1}")
    with pytest.raises(StoreIntegrityError, match=f"schema version {SCHEMA_VERSION + 1}"):
        SQLiteStore(newer / "lowobs.sqlite3")


#: What schema 5 added: each of jobs, uploads and live missions its owner, a job its cancel flag,
#: and the replicas table.
_V5_ADDITIONS = (
    (",\n    owner TEXT,\n    cancel_requested INTEGER NOT NULL DEFAULT 0\n", "\n"),
    (",\n    owner TEXT\n", "\n"),
)


def _schema_4() -> str:
    """The store's schema as version 4 had it, from today's."""
    schema = _SCHEMA.split("CREATE TABLE IF NOT EXISTS replicas")[0]
    for added, before in _V5_ADDITIONS:
        assert added in schema
        schema = schema.replace(added, before)
    assert "owner" not in schema
    return schema


def test_a_store_from_before_the_schema_version_is_migrated_with_its_jobs(tmp_path: Path) -> None:
    """A version-1 store (no meta table, no solver_output) opens with every job in it."""
    legacy = tmp_path / "lowobs.sqlite3"
    version_1 = (
        _schema_4()
        .replace(",\n    solver_output TEXT", "")
        .replace(_UPLOAD_PROGRESS, _NO_UPLOAD_PROGRESS)
    )
    version_1 = version_1.split("CREATE TABLE IF NOT EXISTS meta")[0]
    with sqlite3.connect(legacy) as db:
        db.executescript(version_1)
        db.execute(
            "INSERT INTO jobs (id, status, scenario, created_at) "
            "VALUES ('old', 'succeeded', '{}', 1)"
        )
    store = SQLiteStore(legacy)
    job = store.get_job("old")
    assert job is not None and job.status == "succeeded" and job.solver_output is None
    assert (tmp_path / "lowobs.store-id").read_text().strip() == store.store_id


#: The column version 4 added to the uploads table.
_UPLOAD_PROGRESS = (
    ",\n    progress TEXT NOT NULL DEFAULT '{}'\n);\nCREATE INDEX IF NOT EXISTS uploads_job"
)
_NO_UPLOAD_PROGRESS = "\n);\nCREATE INDEX IF NOT EXISTS uploads_job"


def _old_store(folder: Path, schema: str, version: int, *inserts: str) -> Path:
    """Write a store of schema ``version`` with its marker, holding ``inserts``."""
    database = folder / "lowobs.sqlite3"
    with sqlite3.connect(database) as db:
        db.executescript(schema)
        db.execute(f"INSERT INTO meta (key, value) VALUES ('store_id', 'v{version}')")
        for insert in inserts:
            db.execute(insert)
        db.execute(f"PRAGMA user_version={version}")
    (folder / "lowobs.store-id").write_text(f"v{version}")
    return database


def test_a_version_3_store_keeps_its_uploads_and_gains_their_progress(tmp_path: Path) -> None:
    assert _UPLOAD_PROGRESS in _schema_4()
    database = _old_store(
        tmp_path, _schema_4().replace(_UPLOAD_PROGRESS, _NO_UPLOAD_PROGRESS), 3,
        "INSERT INTO jobs (id, status, scenario, created_at) VALUES ('j', 'succeeded', '{}', 1)",
        "INSERT INTO uploads (id, job_id, status, request, created_at) "
        "VALUES ('u', 'j', 'succeeded', '{}', 2)",
    )  # fmt: skip
    store = SQLiteStore(database)
    upload = store.get_upload("u")
    assert upload is not None and upload.status == "succeeded" and upload.progress == {}
    store.update_upload("u", progress={"stage": "mission", "done": 3, "total": 9})
    assert store.get_upload("u") == replace(
        upload, progress={"stage": "mission", "done": 3, "total": 9}
    )
    with sqlite3.connect(database) as db:
        assert db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION == 6


def test_a_version_4_store_keeps_a_running_job_and_takes_it_over(tmp_path: Path) -> None:
    """Schema 5 gives each job an owner: a v4 job left running has none, so it is re-queued."""
    database = _old_store(
        tmp_path, _schema_4(), 4,
        "INSERT INTO jobs (id, status, scenario, created_at, attempts) "
        "VALUES ('j', 'running', '{}', 1, 1)",
    )  # fmt: skip
    store = SQLiteStore(database)
    job = store.get_job("j")
    assert job is not None and job.owner is None and job.cancel_requested is False
    assert store.recover(0.0).requeued == ["j"]
    claimed = store.claim_job("j")
    assert claimed is not None and claimed.owner == store.replica_id and claimed.attempts == 2


def test_solver_output_goes_with_its_job_not_into_the_service_log(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """11: ``ipopt.print_level: 12`` wrote 77 MiB of solver output into the service's log.

    The worker is a separate process started here, so it writes to the descriptors capfd
    holds: with the capture nothing of IPOPT's reaches them, and the job holds the end of it.
    """
    store = SQLiteStore(tmp_path / "lowobs.sqlite3")
    pool = PlanningPool(store, workers=1, queue_size=2, time_limit_s=120.0)
    pool.start()
    try:
        document = load_scenario("fig7").model_dump(mode="json")
        document["solver"]["ipopt"] = {"print_level": 12}
        document["solver"]["multistart"] = False
        job = store.create_job(document)
        pool.submit(job.id)
        assert _wait(lambda: _status(store, job.id) in FINAL_JOB_STATUSES, 120)
    finally:
        pool.shutdown()
    done = store.get_job(job.id)
    # At print level 12 a slow machine may run out of IPOPT's wall time: the output is kept
    # either way, which is what this is about.
    assert done is not None and done.status in ("succeeded", "failed"), done
    written = capfd.readouterr()
    assert "DenseVector" not in written.out + written.err
    assert len(written.out + written.err) < 10_000
    output = done.solver_output or ""
    assert "DenseVector" in output and output.startswith("[")  # "[35037881 bytes, the last"
    assert len(output.encode()) <= SOLVER_OUTPUT_BYTES + 100


def test_a_short_token_is_refused_at_start_up() -> None:
    """14: a one-character token was accepted without a word."""
    with pytest.raises(ValidationError, match="api_token: got 1 characters, expected at least 16"):
        Settings(api_token=SecretStr("x"))
    assert Settings(api_token=SecretStr("x" * 16)).api_token is not None


def test_reads_need_a_token_and_a_read_token_changes_nothing(api: InProcessClient) -> None:
    """8: anyone with a plan id read its origin, radars, route, items and the vehicles' links."""
    scenario = load_scenario("fig7").model_dump(mode="json")
    created = api.request("POST", "/v1/plans", json=scenario)
    assert created.status_code == 202, created.text
    location = created.headers["location"]
    reader = {"Authorization": f"Bearer {READ_TOKEN}"}
    reads = [location, f"{location}/uploads", f"{location}/solver-output", "/v1/scenarios",
             "/v1/scenarios/fig7", "/v1/vehicle/state?connection=udpout:127.0.0.1:9"]  # fmt: skip
    for path in reads:
        anonymous = api.request("GET", path, headers=NO_AUTH)
        assert anonymous.status_code == 401, (path, anonymous.status_code)
        assert anonymous.headers["www-authenticate"] == "Bearer"
    assert api.request("GET", location, headers=reader).status_code == 200
    assert api.request("GET", "/v1/scenarios", headers=reader).status_code == 200
    # The read token writes nothing: no plan, no cancel, no upload.
    assert api.request("POST", "/v1/plans", json=scenario, headers=reader).status_code == 401
    assert api.request("DELETE", location, headers=reader).status_code == 401
    # The operational endpoints stay open for probes and scrapers.
    for path in ("/healthz", "/metrics"):
        assert api.request("GET", path, headers=NO_AUTH).status_code == 200


def test_a_plan_with_failed_legs_is_a_failed_job_with_its_result_kept(
    pool_store: tuple[PlanningPool, Store],
) -> None:
    """14: a job said 'succeeded' while its result said ``succeeded: false``."""
    pool, store = pool_store
    document = load_scenario("fig7").model_dump(mode="json")
    document["solver"].update({"max_iterations": 2, "multistart": False})
    job = store.create_job(document)
    pool.submit(job.id)
    assert _wait(lambda: _status(store, job.id) in FINAL_JOB_STATUSES, 60)
    done = store.get_job(job.id)
    assert done is not None and done.status == "failed", done
    assert done.result is not None and done.result["succeeded"] is False
    assert done.error is not None and done.error.startswith("leg 1: failed (")


def test_a_vehicle_silent_mid_upload_fails_when_the_readme_says() -> None:
    """14: it failed after 3.5 s where the README said 9 s; both are now stated and measured.

    Spec timeouts: 1.5 s of silence makes it silent, then 5 retries of the 250 ms item timeout.
    """
    vehicle_port = free_udp_port()
    with (
        MockVehicle(f"udpin:127.0.0.1:{vehicle_port}", VehicleConfig()),
        LossyRelay(vehicle_port, LossModel(0.0, 0.0, 0.0)) as relay,
        MavlinkLink(f"udpout:127.0.0.1:{relay.listen_port}") as link,
    ):
        link.wait_heartbeat(5.0)
        cut_at: list[float] = []

        def cut(done: int, total: int) -> None:
            if done == 50 and not cut_at:
                relay.model = LossModel(loss=0.999999, duplicate=0.0, reorder=0.0)
                cut_at.append(time.monotonic())

        with pytest.raises(MissionTimeoutError, match=r"silent through 5 retries of 0\.25 s"):
            MissionClient(link).upload(straight_line_items(200), progress=cut)
        silent_s = time.monotonic() - cut_at[0]
    assert 2.5 < silent_s < 6.0, silent_s  # 1.5 s to be silent + 6 x 0.25 s, and scheduling


def test_each_vehicle_is_reached_with_its_own_signing_key(tmp_path: Path) -> None:
    """2: the API never signed. Now every link it opens is signed with the vehicle's passphrase.

    Two signed mock vehicles: the one whose passphrase the service holds answers; the other,
    configured with a wrong one, is never believed (its signed messages fail the check): 504.
    """
    right, wrong = free_udp_port(), free_udp_port()
    connections = [f"udpout:127.0.0.1:{right}", f"udpout:127.0.0.1:{wrong}"]
    settings = Settings(
        api_token=SecretStr(TOKEN), data_dir=tmp_path, workers=1, upload_allowlist=connections,
        upload_heartbeat_timeout_s=1.5,
        vehicle_signing_passphrases={connections[0]: SecretStr("vehicle-one-secret"),
                                     connections[1]: SecretStr("not-its-secret")},
    )  # fmt: skip
    with (
        MockVehicle(f"udpin:127.0.0.1:{right}", key=signing_key("vehicle-one-secret")),
        MockVehicle(f"udpin:127.0.0.1:{wrong}", key=signing_key("vehicle-two-secret")),
    ):
        with InProcessClient(create_app(settings), headers=AUTH) as client:
            good = client.request("GET", "/v1/vehicle/state", params={"connection": connections[0]})
            bad = client.request("GET", "/v1/vehicle/state", params={"connection": connections[1]})
    assert good.status_code == 200 and good.json()["mode"] == "MANUAL", good.text
    assert bad.status_code == 504 and "no HEARTBEAT" in bad.json()["detail"]
    assert "secret" not in good.text + bad.text


def test_a_listening_link_hears_only_the_vehicle_once_it_has_heard_it() -> None:
    """2, udpin: a ground station that listens took datagrams from anyone who sent to its port.

    The vehicle dials in (udpout to the ground station's udpin); after its heartbeat a forger
    on the same host sends a STATUSTEXT as the same system: it never reaches the link.
    """
    port = free_udp_port()
    with MavlinkLink(f"udpin:127.0.0.1:{port}") as link:
        with MockVehicle(f"udpout:127.0.0.1:{port}", VehicleConfig()):
            link.wait_heartbeat(5.0)
            with MavlinkLink(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1,
                             heartbeat=None) as forger:  # fmt: skip
                for _ in range(10):
                    forger.send("statustext", mavlink.MAV_SEVERITY_CRITICAL, b"forged: land now")
                    time.sleep(0.02)
                with pytest.raises(LinkTimeoutError):
                    link.recv(["STATUSTEXT"], 1.0)
                assert link.recv(["HEARTBEAT"], 3.0).get_srcSystem() == 1  # the vehicle's own
