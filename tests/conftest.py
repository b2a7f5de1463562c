"""Shared test settings."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    """Seeded generator: every random test input is reproducible."""
    return np.random.default_rng(20261213)
