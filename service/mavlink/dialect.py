"""pymavlink's MAVLink 2 ``ardupilotmega`` dialect, imported so that mission_type is on the wire.

``ardupilotmega`` is ``common`` plus ArduPilot's own messages (WIND, the wind estimate an upload
corrects its airspeeds with); the common messages and enums are the same objects.

pymavlink picks MAVLink 1 or 2 when ``mavutil`` is first imported, from the ``MAVLINK20``
environment variable; without it the MISSION_* messages lose their mission_type extension. Every
module of lowobs that needs the dialect or ``mavutil`` imports them from here.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # before mavutil: else mission_type is not on the wire

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["mavlink", "mavutil"]
