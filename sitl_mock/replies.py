"""Answers to a ground station's message, addressed to the system and component that sent it."""

from __future__ import annotations

from typing import Any

from service.mavlink.link import MavlinkLink


def send_to(link: MavlinkLink, msg: Any, name: str, *args: Any) -> None:
    """Send message ``name`` (target system and component first) to ``msg``'s sender."""
    link.send(name, msg.get_srcSystem(), msg.get_srcComponent(), *args)


def acknowledge(link: MavlinkLink, msg: Any, result: int, mission_type: int = 0) -> None:
    """Answer ``msg`` with MISSION_ACK ``result`` (a MAV_MISSION_RESULT)."""
    send_to(link, msg, "mission_ack", result, mission_type)
