"""A real PostgreSQL server for the tests: initdb into a temporary folder, on 127.0.0.1.

Debian's server binaries are found through ``LOWOBS_POSTGRES_BIN`` (a folder holding
``initdb`` and ``postgres``), ``/usr/lib/postgresql/*/bin`` or ``PATH``. PostgreSQL refuses to
run as root, so under root the cluster belongs to the ``postgres`` user and the server runs as
it. Trust authentication on loopback only: a throwaway cluster.
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import signal
import subprocess
import tempfile
import time
import uuid
from pathlib import Path

import psycopg

from tests.conftest import free_tcp_port, stop_process


def postgres_bin() -> Path | None:
    """Return the folder of ``initdb`` and ``postgres``, or None where there is none."""
    given = os.environ.get("LOWOBS_POSTGRES_BIN")
    if given:
        return Path(given)
    for folder in sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True):
        if Path(folder, "initdb").exists():
            return Path(folder)
    found = shutil.which("initdb")
    return Path(found).resolve().parent if found else None


class PostgresServer:
    """One throwaway cluster; :meth:`database` gives each test a database of its own."""

    USER = "lowobs"

    def __init__(self, binaries: Path) -> None:
        self.binaries = binaries
        self.folder = Path(tempfile.mkdtemp(prefix="lowobs-pg-"))
        self.port = free_tcp_port()
        #: Under root, the server's processes run as the postgres user (it refuses root).
        self._as: dict[str, object] = {}
        if os.getuid() == 0:
            account = pwd.getpwnam("postgres")
            os.chown(self.folder, account.pw_uid, account.pw_gid)
            self._as = {"user": account.pw_uid, "group": account.pw_gid, "extra_groups": []}
        self.data = self.folder / "data"
        subprocess.run(
            [str(binaries / "initdb"), "-D", str(self.data), "-U", self.USER,
             "-A", "trust", "-E", "UTF8", "--no-sync"],
            check=True, capture_output=True, text=True, cwd=self.folder, **self._as,  # type: ignore[call-overload]
        )  # fmt: skip
        self.log = (self.folder / "server.log").open("w")
        self.process = subprocess.Popen(
            [str(binaries / "postgres"), "-D", str(self.data), "-p", str(self.port),
             "-c", "listen_addresses=127.0.0.1", "-c", f"unix_socket_directories={self.folder}",
             "-c", "fsync=off", "-c", "max_connections=200"],
            stdout=self.log, stderr=subprocess.STDOUT, cwd=self.folder, **self._as,  # type: ignore[call-overload]
        )  # fmt: skip
        deadline = time.monotonic() + 30
        while True:
            try:
                psycopg.connect(self.url("postgres"), connect_timeout=2).close()
                break
            except psycopg.OperationalError:
                if self.process.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(
                        "PostgreSQL did not start: " + (self.folder / "server.log").read_text()
                    ) from None
                time.sleep(0.1)

    def url(self, database: str) -> str:
        """Return the libpq URL of ``database`` on this server."""
        return f"postgresql://{self.USER}@127.0.0.1:{self.port}/{database}"

    def database(self) -> str:
        """Create an empty database; return its URL."""
        name = f"t_{uuid.uuid4().hex[:12]}"
        with psycopg.connect(self.url("postgres"), autocommit=True) as connection:
            connection.execute(f"CREATE DATABASE {name}")
        return self.url(name)

    def stop(self) -> None:
        """Stop the server and remove its cluster."""
        if self.process.poll() is None:  # SIGINT: PostgreSQL's fast shutdown (TERM waits for
            self.process.send_signal(signal.SIGINT)  # every client to leave)
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                stop_process(self.process, timeout_s=5)
        self.log.close()
        shutil.rmtree(self.folder, ignore_errors=True)
