"""A real local Ray cluster for the tests: a head node and a second worker node joined to it.

Each node is ``ray start --block`` in a process of its own (one CPU each, no dashboard, usage
statistics off) on 127.0.0.1, with a temporary folder and an authentication token of its own
(Ray 2.61 refuses a cluster without one). :attr:`env` is what a client needs to join it.
"""

from __future__ import annotations

import os
import secrets
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tests.conftest import free_tcp_port, stop_process


class RayCluster:
    """``nodes`` nodes of ``cpus`` logical CPUs each; stop with :meth:`stop`."""

    def __init__(self, nodes: int = 2, cpus: int = 1) -> None:
        # Ray's sockets live under the temporary folder: its path must stay short (AF_UNIX).
        self.folder = Path(tempfile.mkdtemp(prefix="ray-", dir="/tmp"))
        token = self.folder / "token"
        token.write_text(secrets.token_hex(32))
        token.chmod(0o600)
        self.port = free_tcp_port()
        self.address = f"127.0.0.1:{self.port}"
        self.env = {
            "RAY_ADDRESS": self.address, "RAY_AUTH_TOKEN_PATH": str(token),
            "RAY_USAGE_STATS_ENABLED": "0",
        }  # fmt: skip
        ray = str(Path(sys.executable).with_name("ray"))
        common = [
            "--block",
            f"--num-cpus={cpus}",
            "--node-ip-address=127.0.0.1",
            "--disable-usage-stats",
        ]
        self._logs = [(self.folder / f"node-{n}.log").open("w") for n in range(nodes)]
        self.nodes = [self._start([ray, "start", "--head", f"--port={self.port}",
                                   "--include-dashboard=false",
                                   f"--temp-dir={self.folder / 'tmp'}", *common], 0)]  # fmt: skip
        self._wait_for(1)
        for n in range(1, nodes):
            self.nodes.append(self._start([ray, "start", f"--address={self.address}", *common], n))
        self._wait_for(nodes)

    def _start(self, command: list[str], n: int) -> subprocess.Popen[bytes]:
        return subprocess.Popen(
            command, env={**os.environ, **self.env}, stdout=self._logs[n],
            stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip

    def _wait_for(self, nodes: int) -> None:
        """Wait until ``nodes`` nodes are alive in the cluster (asked in a throwaway process)."""
        probe = (
            "import ray; ray.init(log_to_driver=False); print(sum(n['Alive'] for n in ray.nodes()))"
        )
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            done = subprocess.run(
                [sys.executable, "-c", probe], env={**os.environ, **self.env},
                capture_output=True, text=True, timeout=60,
            )  # fmt: skip
            if done.returncode == 0 and done.stdout.strip().splitlines()[-1:] == [str(nodes)]:
                return
            time.sleep(0.5)
        logs = "\n".join(p.read_text()[-2000:] for p in self.folder.glob("node-*.log"))
        raise RuntimeError(f"the Ray cluster did not reach {nodes} nodes in 60 s:\n{logs}")

    def stop(self) -> None:
        """Stop every node (``ray start --block`` ends its node's processes as it ends)."""
        for node in reversed(self.nodes):
            stop_process(node, timeout_s=30)
        for log in self._logs:
            log.close()
        shutil.rmtree(self.folder, ignore_errors=True)
