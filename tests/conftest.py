"""Shared test configuration: headless plotting/rendering and common fixtures."""

import os

os.environ["MPLBACKEND"] = "Agg"
os.environ["SDL_VIDEODRIVER"] = "dummy"

import numpy as np  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture
def rng():
    """A fresh seeded generator per test (no global randomness)."""
    return np.random.default_rng(20240601)
