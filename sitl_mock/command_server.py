"""The vehicle side of MAVLink's command and parameter protocols, beside the mission protocol.

COMMAND_LONG: set the current item (DO_SET_MISSION_CURRENT), arm or disarm, start the mission
(MISSION_START, or DO_SET_MODE to AUTO) and AUTOPILOT_VERSION on request; PARAM_REQUEST_READ by
name (the envelope an upload checks). What the vehicle does with them is the vehicle's
(:class:`~sitl_mock.held_mission.VehicleCommands`); the current item is the mission server's.
"""

from __future__ import annotations

from typing import Any

from service.mavlink.dialect import mavlink, mavutil
from service.mavlink.link import MavlinkLink
from sitl_mock.autopilot import ARDUPLANE_AUTO, PX4_AUTO_MISSION
from sitl_mock.held_mission import VehicleCommands
from sitl_mock.mission_server import MissionServer

#: Every message the server handles.
COMMAND_MESSAGES = ("COMMAND_LONG", "PARAM_REQUEST_READ")


class CommandServer:
    """Answers a ground station's commands and parameter reads on ``link`` for ``vehicle``.

    Parameters
    ----------
    link
        The vehicle's MAVLink link.
    vehicle
        What arming and the start do.
    missions
        The mission server, whose current item DO_SET_MISSION_CURRENT sets.
    parameters
        What PARAM_REQUEST_READ by name answers (the envelope an upload checks).
    """

    def __init__(
        self,
        link: MavlinkLink,
        vehicle: VehicleCommands,
        missions: MissionServer,
        parameters: dict[str, float] | None = None,
    ) -> None:
        self.link, self.vehicle, self.missions = link, vehicle, missions
        self.parameters = dict(parameters or {})

    def handle(self, msg: Any) -> None:
        """Answer one message of :data:`COMMAND_MESSAGES` (others are not this server's)."""
        handler = getattr(self, f"_on_{msg.get_type().lower()}", None)
        if handler is not None:
            handler(msg)

    # -- parameters --------------------------------------------------------------------------
    def _on_param_request_read(self, msg: Any) -> None:
        name = str(msg.param_id).rstrip("\x00")
        if name not in self.parameters:
            return  # an unknown name goes unanswered
        index = sorted(self.parameters).index(name)
        self.link.send(
            "param_value", name.encode(), self.parameters[name],
            mavlink.MAV_PARAM_TYPE_REAL32, len(self.parameters), index,
        )  # fmt: skip

    # -- commands ----------------------------------------------------------------------------
    def _command_ack(self, msg: Any, command: int, result: int) -> None:
        self.link.send(
            "command_ack", command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def _on_command_long(self, msg: Any) -> None:
        command = int(msg.command)
        accepted, denied = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
        if command == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            ok = self.missions.set_current(int(msg.param1))
            self._command_ack(msg, command, accepted if ok else denied)
            if ok:
                self.vehicle.send_mission_current()
        elif command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            ok = self.vehicle.arm(bool(round(msg.param1)))
            self._command_ack(msg, command, accepted if ok else denied)
        elif command == mavlink.MAV_CMD_MISSION_START:
            self._command_ack(msg, command, accepted if self.vehicle.begin_flight() else denied)
        elif command == mavlink.MAV_CMD_DO_SET_MODE:
            auto = int(msg.param2) in (
                ARDUPLANE_AUTO,
                PX4_AUTO_MISSION,
                mavutil.PX4_CUSTOM_MAIN_MODE_AUTO,
            )
            ok = self.vehicle.begin_flight() if auto else True
            self._command_ack(msg, command, accepted if ok else denied)
        elif command in (
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
            mavlink.MAV_CMD_REQUEST_MESSAGE,
        ) and (
            command != mavlink.MAV_CMD_REQUEST_MESSAGE
            or int(msg.param1) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        ):
            self._command_ack(msg, command, accepted)
            self._send_autopilot_version()
        else:
            self._command_ack(msg, command, mavlink.MAV_RESULT_UNSUPPORTED)

    def _send_autopilot_version(self) -> None:
        capabilities = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        )
        self.link.send(
            "autopilot_version", capabilities, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0,
        )  # fmt: skip
