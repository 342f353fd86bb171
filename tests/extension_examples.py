"""The worked examples of docs/extending.md (examples/extending/), imported by the tests, and the
registries they fill, restored after each test (shared by the layer folders)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "extending"


def load_example(name: str):
    """Import ``examples/extending/<name>.py`` (which registers what it defines)."""
    spec = importlib.util.spec_from_file_location(f"extending_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while building the class
    spec.loader.exec_module(module)
    return module


def restoring_registries(monkeypatch):
    """A generator for a fixture: yields :func:`load_example`; afterwards every registry an example
    (or the test) filled is as it was: plants, link models, controllers, reward terms, operators,
    human models, network presets and scenario presets."""
    import consensus_env.network as network
    from baselines.policies import registry as operators
    from baselines.policies.human import MODELS as HUMAN_MODELS
    from consensus_env.control import SERVOS
    from consensus_env.graph import PRESETS
    from consensus_env.link_models import LINK_MODELS
    from consensus_env.plants import PLANTS, base
    from consensus_env.rewards import REWARD_TERMS
    from consensus_env.scenarios import PRESETS as SCENARIO_PRESETS

    monkeypatch.setattr(base, "_FACTORIES", dict(base._FACTORIES))
    monkeypatch.setattr(PLANTS, "_registry", base._FACTORIES)
    for names in (network.LOSS_MODELS, network.DELAY_MODELS):
        monkeypatch.setattr(names, "_registry", LINK_MODELS)
    registries = (LINK_MODELS, SERVOS, REWARD_TERMS, operators._REGISTRY, HUMAN_MODELS, PRESETS, SCENARIO_PRESETS)
    saved = [dict(r) for r in registries]
    yield load_example
    for r, before in zip(registries, saved):
        r.clear()
        r.update(before)
