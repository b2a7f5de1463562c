"""A loopback TCP relay whose open connections a test can cut, as a dropped network does."""

from __future__ import annotations

import socket
import threading
from types import TracebackType


class TcpRelay:
    """Accepts on 127.0.0.1 (a free port) and relays each connection to ``target_port``.

    :meth:`cut` closes every connection open now, both ways (their peers see a reset or an
    end); new connections are relayed as before.
    """

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.port: int = self._listener.getsockname()[1]
        self._open: list[socket.socket] = []
        self._lock = threading.Lock()
        self.cuts = 0
        threading.Thread(target=self._accept, name="tcp-relay", daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._listener.accept()
            except OSError:
                return  # closed
            server = socket.create_connection(("127.0.0.1", self.target_port))
            with self._lock:
                self._open += [client, server]
            for a, b in ((client, server), (server, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, source: socket.socket, sink: socket.socket) -> None:
        try:
            while data := source.recv(65536):
                sink.sendall(data)
        except OSError:
            pass  # cut, or the other side went
        finally:
            self._close(source, sink)

    def _close(self, *sockets: socket.socket) -> None:
        with self._lock:
            for s in sockets:
                if s in self._open:
                    self._open.remove(s)
                    try:
                        s.shutdown(socket.SHUT_RDWR)
                    except OSError:
                        pass
                    s.close()

    def cut(self) -> None:
        """Close every connection open now."""
        with self._lock:
            open_now = list(self._open)
        self._close(*open_now)
        self.cuts += 1

    def close(self) -> None:
        """Stop accepting and cut what is open."""
        self._listener.close()
        self.cut()

    def __enter__(self) -> TcpRelay:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
