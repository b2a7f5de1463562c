"""Connection strings as a typed value: only the kinds lowobs supports, in one normal form.

A pymavlink connection string is a small program: ``mavlink_connection`` opens a TCP or UDP
socket, a serial port, a log file, or runs an executable whose path has ``/bin/`` in it. lowobs
parses the string itself into a :class:`Connection` of one of five kinds (``udpin``, ``udpout``,
``tcp``, ``tcpin``, ``serial``) and hands pymavlink only what it rebuilt from that. The normal form
(:meth:`Connection.__str__`) is what the allowlist holds and is compared in, and what names one
vehicle (one upload at a time each): ``udp:`` is ``udpin:``, ports lose leading zeros, host names
are lower case, a serial device is its resolved path under /dev with its baud.
"""

from __future__ import annotations

import ipaddress
import os
import re
import stat
from dataclasses import dataclass
from typing import Literal

__all__ = ["DEFAULT_SERIAL_BAUD", "Connection", "ConnectionStringError", "shown"]

Kind = Literal["udpin", "udpout", "tcp", "tcpin", "serial"]
#: pymavlink's spelling of each network kind (``udp:`` is its alias of ``udpin:``).
_NETWORK_KINDS: dict[str, Kind] = {
    "udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcp": "tcp", "tcpin": "tcpin",
}  # fmt: skip
#: A telemetry radio's usual rate (SiK radios, ArduPilot's SERIAL1_BAUD default 57).
DEFAULT_SERIAL_BAUD = 57600
_BAUDS = range(1200, 4_000_001)
_HOST_LABEL = re.compile(r"^(?!-)[a-z0-9-]{1,63}(?<!-)$")
_DEVICE = re.compile(r"^/dev/[A-Za-z0-9_./\-]+$")
_EXAMPLES = (
    "'udpin:0.0.0.0:14550', 'udpout:127.0.0.1:14550', 'tcp:127.0.0.1:5760', "
    "'tcpin:0.0.0.0:5760' or '/dev/ttyUSB0,57600'"
)
#: How much of a received value an error message repeats.
_SHOWN_CHARS = 80


class ConnectionStringError(ValueError):
    """A connection string pymavlink would not open, or that this service does not allow."""


def shown(value: object) -> str:
    """``repr(value)``, cut to 80 characters: errors name what they got without echoing 100 KB."""
    text = repr(value)
    if len(text) <= _SHOWN_CHARS:
        return text
    size = len(value) if isinstance(value, str) else len(text)
    return f"{text[: _SHOWN_CHARS - 12]}...' ({size} chars)"


def _host(text: str, whole: str) -> str:
    try:
        return str(ipaddress.IPv4Address(text))
    except ValueError:
        pass
    name = text.lower().rstrip(".")
    labels = name.split(".")
    # "127.1", "0x7f.1" and "2130706433" resolve to 127.0.0.1 through inet_aton: numeric forms
    # other than the dotted quad are refused, so one address has one spelling.
    numeric = all(re.fullmatch(r"\d+|0x[0-9a-f]*", label) for label in labels)
    if len(name) > 253 or numeric or not all(_HOST_LABEL.match(label) for label in labels):
        raise ConnectionStringError(
            f"connection: got host {shown(text)} in {shown(whole)}, expected a dotted-quad IPv4 "
            "address or a host name"
        )
    return name


@dataclass(frozen=True)
class Connection:
    """A parsed connection: a network endpoint or a serial device.

    Attributes
    ----------
    kind
        ``udpin``/``tcpin`` listen on ``host:port``; ``udpout``/``tcp`` reach ``host:port``;
        ``serial`` opens ``device`` at ``baud``.
    """

    kind: Kind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_SERIAL_BAUD

    @classmethod
    def parse(cls, text: object) -> Connection:
        """Parse a connection string, or raise :class:`ConnectionStringError` naming it.

        A serial device is resolved (``os.path.realpath``) and must stay under /dev; where it
        exists it must be a character device (:meth:`require_device` checks that it exists too).
        """
        if not isinstance(text, str) or not text or len(text) > 300 or text != text.strip():
            raise ConnectionStringError(
                f"connection: got {shown(text)}, expected a pymavlink connection string such as "
                f"{_EXAMPLES}"
            )
        if text.startswith("/dev/"):
            return cls._serial(text)
        kind, _, rest = text.partition(":")
        host, _, port = rest.rpartition(":")
        if kind not in _NETWORK_KINDS or not host or not port.isdigit():
            raise ConnectionStringError(
                f"connection: got {shown(text)}, expected a pymavlink connection string such as "
                f"{_EXAMPLES} (kinds: udpin, udp, udpout, tcp, tcpin, or a serial device)"
            )
        number = int(port)
        if not 0 < number < 65536:
            raise ConnectionStringError(
                f"connection: got port {shown(port)} in {shown(text)}, expected 1-65535"
            )
        return cls(_NETWORK_KINDS[kind], host=_host(host, text), port=number)

    @classmethod
    def _serial(cls, text: str) -> Connection:
        path, _, baud = text.partition(",")
        if not _DEVICE.match(path) or (baud and not (baud.isdigit() and int(baud) in _BAUDS)):
            raise ConnectionStringError(
                f"connection: got {shown(text)}, expected a serial device such as "
                "'/dev/ttyUSB0,57600' (baud 1200-4000000)"
            )
        device = os.path.realpath(path)
        connection = cls("serial", device=device, baud=int(baud) if baud else DEFAULT_SERIAL_BAUD)
        # pymavlink runs an existing regular file whose path has "/bin/" in it: only a character
        # device (a serial port, a pty) under /dev is ever opened.
        if not device.startswith("/dev/") or (
            os.path.exists(device) and not stat.S_ISCHR(os.stat(device).st_mode)
        ):
            raise ConnectionStringError(
                f"connection: got {shown(text)}, which is not a serial device under /dev "
                "(expected e.g. '/dev/ttyUSB0,57600' naming a character device)"
            )
        return connection

    def require_device(self) -> Connection:
        """Return self if a serial connection's device exists now (network ones always pass)."""
        if self.kind == "serial" and not (
            os.path.exists(self.device) and stat.S_ISCHR(os.stat(self.device).st_mode)
        ):
            raise ConnectionStringError(
                f"connection: got {shown(str(self))}, which is not a serial device under /dev "
                "that exists (expected e.g. '/dev/ttyUSB0,57600' naming a character device)"
            )
        return self

    @property
    def listens(self) -> bool:
        """Whether lowobs waits for the peer here (``udpin``, ``tcpin``) rather than reaching it."""
        return self.kind in ("udpin", "tcpin")

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.device},{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"
