"""Shared test settings."""

from __future__ import annotations

import asyncio
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
import numpy as np
import pytest

from planner.geodesy import geodetic_to_local
from planner.leg.transcription import compile_shapes, popup_shapes
from planner.mission import MissionPlan, plan_mission
from planner.scenario import Origin, load_scenario
from planner.track import TrackSamples

# Before any test module imports pymavlink (mavwp, mavutil): MAVLink 2, as the service uses it.
import service.mavlink.dialect  # noqa: F401  isort: skip

if TYPE_CHECKING:
    from sitl_mock.vehicle import MockVehicle
    from tests.postgres_server import PostgresServer
    from tests.ray_cluster import RayCluster


@pytest.fixture
def rng() -> np.random.Generator:
    """Seeded generator: every random test input is reproducible."""
    return np.random.default_rng(20261213)


def mock_flown_track(origin: Origin, vehicle: MockVehicle) -> TrackSamples:
    """The mock's flight since the mission started, in the scenario's local frame (km)."""
    track = vehicle.mission_track
    north, east, _ = geodetic_to_local(
        origin, [s.lat_deg for s in track], [s.lon_deg for s in track]
    )
    return TrackSamples(
        np.array([s.t_s for s in track]), north, east,
        np.array([s.velocity_north_m_s for s in track]) / 1000.0,
        np.array([s.velocity_east_m_s for s in track]) / 1000.0,
    )  # fmt: skip


def free_udp_port() -> int:
    """Return a UDP port on 127.0.0.1 that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


@pytest.fixture(scope="session")
def fig7_plan() -> MissionPlan:
    """The fig7 mission, planned once per test session."""
    return plan_mission(load_scenario("fig7"))


@pytest.fixture(scope="session")
def fig8_plan() -> MissionPlan:
    """The fig8 mission, planned once per test session."""
    return plan_mission(load_scenario("fig8"))


@pytest.fixture(scope="session")
def sitl_plan() -> MissionPlan:
    """The ``sitl`` mission (scaled to ArduPlane SITL's plane), planned once per test session."""
    return plan_mission(load_scenario("sitl"))


@pytest.fixture(scope="session")
def fig9_plan() -> MissionPlan:
    """The fig9 mission, planned once per test session.

    With the leg shapes a pop-up radar's re-plan needs compiled (once per machine, about 30 s
    cold): the live tests fly at 40x, where 740 mission seconds are 18 s of wall time, less than
    those compiles take, and a first re-plan would solve in the virtual machine beside them.
    """
    scenario = load_scenario("fig9")
    compile_shapes(popup_shapes(scenario), jobs=os.cpu_count() or 1)
    return plan_mission(scenario)


ROOT = Path(__file__).resolve().parents[1]


def stop_process(proc: subprocess.Popen[Any], timeout_s: float) -> None:
    """SIGTERM a process we started, then kill it if it has not ended in ``timeout_s``."""
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def arduplane_sitl_binary() -> Path | None:
    """ArduPlane SITL: ``$LOWOBS_ARDUPLANE_SITL`` (the binary or its folder), else ../shared."""
    configured = os.environ.get("LOWOBS_ARDUPLANE_SITL")
    candidates = [Path(configured)] if configured else []
    candidates.append(ROOT.parent / "shared" / "ardupilot-sitl")
    for candidate in candidates:
        binary = candidate / "arduplane" if candidate.is_dir() else candidate
        if binary.is_file() and os.access(binary, os.X_OK):
            return binary
    return None


@dataclass(frozen=True)
class ArduPlaneSitl:
    """A running ArduPlane SITL: where to connect, and where it says its home is."""

    connection: str
    home: tuple[float, float, float]
    #: Another of its serial ports (SERIAL1): a second ground station, e.g. a listener.
    second_connection: str = ""


def _free_sitl_instance() -> int:
    """An instance number whose SERIAL0 port (5760 + 10 N) nothing listens on.

    Each pytest-xdist worker looks in a range of its own (gw0: 1-19, gw1: 20-38, ...): two
    SITLs starting at once in two workers would otherwise both find instance 1 free.
    """
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw")
    first = 1 + 19 * (int(worker) if worker.isdigit() else 0)
    for instance in range(first, first + 19):
        with socket.socket() as sock:
            if sock.connect_ex(("127.0.0.1", 5760 + 10 * instance)) != 0:
                return instance
    raise RuntimeError(f"no free ArduPlane SITL instance port for instances {first}-{first + 18}")


@contextmanager
def running_arduplane(workdir: Path) -> Iterator[ArduPlaneSitl]:
    """Start ArduPlane SITL in ``workdir`` (its eeprom and logs), ready for a mission, or skip."""
    binary = arduplane_sitl_binary()
    if binary is None:
        pytest.skip(
            "ArduPlane SITL not found: set LOWOBS_ARDUPLANE_SITL or put it in "
            "../shared/ardupilot-sitl/arduplane"
        )
    from service.mavlink.items import straight_line_items
    from service.mavlink.link import MavlinkError, MavlinkLink
    from service.mavlink.protocol import MissionClient

    instance = _free_sitl_instance()
    home = (35.0, -117.0, 0.0)
    log = (workdir / "sitl.log").open("w")
    proc = subprocess.Popen(
        [str(binary), "--model", "plane", "--home", f"{home[0]},{home[1]},{home[2]},225",
         "--defaults", str(binary.parent / "plane.parm"), "--speedup", "10", "-w",
         f"-I{instance}"],
        cwd=workdir, stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    connection = f"tcp:127.0.0.1:{5760 + 10 * instance}"
    try:
        deadline = time.monotonic() + 60
        while True:  # its mission storage answers NO_SPACE for the first seconds after boot
            assert proc.poll() is None, (workdir / "sitl.log").read_text()[-2000:]
            try:
                with MavlinkLink(connection) as link:
                    link.wait_heartbeat(10.0)
                    MissionClient(link).upload(straight_line_items(2))
                break
            except (MavlinkError, OSError) as exc:
                if time.monotonic() > deadline:
                    raise AssertionError(f"ArduPlane SITL not ready in 60 s: {exc}") from exc
                time.sleep(1.0)
        yield ArduPlaneSitl(connection, home, f"tcp:127.0.0.1:{5762 + 10 * instance}")
    finally:
        stop_process(proc, timeout_s=10)
        log.close()


@pytest.fixture(scope="module")
def arduplane_sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ArduPlaneSitl]:
    """ArduPlane SITL for the tests of one module (its README: ../shared/ardupilot-sitl), or a skip.

    Started on the ground at its home, shared by the module's tests in their order, and stopped
    after them: left running, it takes a quarter of a core from the rest of the suite.
    """
    with running_arduplane(tmp_path_factory.mktemp("arduplane")) as sitl:
        yield sitl


class InProcessClient:
    """A synchronous face on an ``httpx.AsyncClient`` bound to the app, in one event loop."""

    def __init__(self, app: Any, headers: dict[str, str] | None = None) -> None:
        self.runner = asyncio.Runner()
        self.app = app
        self.client = httpx.AsyncClient(
            transport=httpx.ASGITransport(app=app), base_url="http://lowobs.test",
            headers=headers,
        )  # fmt: skip
        self._lifespan = app.router.lifespan_context(app)
        self.runner.run(self._lifespan.__aenter__())

    def request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        """Send one request and return its response."""
        response: httpx.Response = self.runner.run(self.client.request(method, path, **kwargs))
        return response

    def __enter__(self) -> InProcessClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Run the lifespan's shutdown and close the loop."""
        self.runner.run(self._lifespan.__aexit__(None, None, None))
        self.runner.run(self.client.aclose())
        self.runner.close()


#: An Authorization header that carries no token: overrides a client's default one.
NO_AUTH = {"Authorization": ""}


TOKEN = "test-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def free_tcp_port() -> int:
    """Return a TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


@contextmanager
def served(
    data_dir: Path, allowlist: str = "", args: tuple[str, ...] = (), **env: str
) -> Iterator[httpx.Client]:
    """Run ``lowobs serve`` in a subprocess until the block ends (SIGTERM, then wait)."""
    port = free_tcp_port()
    environment = {
        **os.environ, "LOWOBS_API_TOKEN": TOKEN, "LOWOBS_DATA_DIR": str(data_dir),
        "LOWOBS_UPLOAD_ALLOWLIST": allowlist, "LOWOBS_WORKERS": "2", **env,
    }  # fmt: skip
    # The log goes to a file: a pipe nobody reads fills up and blocks the server (seen).
    log = (data_dir / f"serve-{port}.log").open("w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "service.cli", "serve", "--port", str(port), *args],
        env=environment, stdout=log, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0, headers=AUTH)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if client.get("/readyz").status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert proc.poll() is None, (data_dir / f"serve-{port}.log").read_text()
            time.sleep(0.2)
        else:
            raise AssertionError("the service did not become ready in 60 s")
        client.headers["X-Test-Pid"] = str(proc.pid)
        yield client
    finally:
        client.close()
        stop_process(proc, timeout_s=20)
        log.close()


def poll_status(
    client: httpx.Client, path: str, until: set[str], timeout_s: float
) -> dict[str, Any]:
    """GET ``path`` until its ``status`` is one of ``until`` or ``timeout_s`` passed."""
    deadline = time.monotonic() + timeout_s
    while True:
        body: dict[str, Any] = client.get(path).json()
        if body["status"] in until or time.monotonic() > deadline:
            return body
        time.sleep(0.2)


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresServer]:
    """One real PostgreSQL server for the session (skips where none is installed)."""
    from tests.postgres_server import PostgresServer, postgres_bin

    binaries = postgres_bin()
    if binaries is None:
        pytest.skip(
            "no PostgreSQL server binaries (tests/ensure_postgres.sh installs Debian's; or set "
            "LOWOBS_POSTGRES_BIN to a folder holding initdb and postgres)"
        )
    server = PostgresServer(binaries)
    yield server
    server.stop()


@pytest.fixture
def postgres_url(postgres_server: PostgresServer) -> str:
    """The URL of an empty database of its own on the session's server."""
    return postgres_server.database()


@pytest.fixture(scope="session")
def ray_cluster() -> Iterator[RayCluster]:
    """One real local Ray cluster of two nodes for the session (skips without Ray)."""
    pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[dev]' has it)")
    from tests.ray_cluster import RayCluster

    cluster = RayCluster()
    yield cluster
    cluster.stop()
