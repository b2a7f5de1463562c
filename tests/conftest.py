"""Shared test settings."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from planner.mission import MissionPlan, plan_mission
from planner.scenario import load_scenario

# Before any test module imports pymavlink (mavwp, mavutil): MAVLink 2, as the service uses it.
import service.mavlink.dialect  # noqa: F401  isort: skip


@pytest.fixture
def rng() -> np.random.Generator:
    """Seeded generator: every random test input is reproducible."""
    return np.random.default_rng(20261213)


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
def fig9_plan() -> MissionPlan:
    """The fig9 mission, planned once per test session."""
    return plan_mission(load_scenario("fig9"))
