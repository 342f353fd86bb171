"""Shared test configuration: headless plotting/rendering, the layer markers and common fixtures.

The tests are grouped by layer, one folder each, and every test is marked with its layer so that
``pytest -m core`` (or ``envs``, ``baselines``, ``reliability``) runs one of them:

* ``core``: the arm model, networks, control laws and kernels, the plants, Theorem 1, Sec. V;
* ``envs``: the operator environments, their failure semantics, rendering, play and recording;
* ``baselines``: policies, evaluation, the benchmark, the optimum, training;
* ``reliability``: fuzzing, lifecycle, long runs, determinism across processes, speed.
"""

import os

os.environ["MPLBACKEND"] = "Agg"
os.environ["SDL_VIDEODRIVER"] = "dummy"

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# Property tests draw the same examples on every run ("seeded runs are bit-for-bit
# reproducible", the suite too); HYPOTHESIS_PROFILE=explore draws new ones each run, to search.
settings.register_profile("reproducible", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "reproducible"))


@pytest.fixture
def rng():
    """A fresh seeded generator per test (no global randomness)."""
    return np.random.default_rng(20240601)


@pytest.fixture
def reward_registry():
    """The reward-term registry as it is; terms a test registers are gone afterwards."""
    from consensus_env.rewards import REWARD_TERMS

    saved = dict(REWARD_TERMS)
    yield REWARD_TERMS
    REWARD_TERMS.clear()
    REWARD_TERMS.update(saved)


LAYERS = ("core", "envs", "baselines", "reliability")


def pytest_collection_modifyitems(config, items):
    for item in items:
        layer = item.path.parent.name
        if layer in LAYERS:
            item.add_marker(getattr(pytest.mark, layer))
