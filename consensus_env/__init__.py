"""consensus_env: the observer-based adaptive task-space consensus controller of the paper,
simulated on pymunk arms, with operator environments for RL.

    import consensus_env as ce
    traj = ce.simulate(ce.paper_scenario(), duration=40.0)

``import consensus_env`` registers the environments with Gymnasium (and PettingZoo's registry):
at once if those are imported already, else at the end of their import (so a program that never
imports them, such as ``consensus-env --help``, does not pay for their start-up).  It imports
nothing else: the names below, and the submodules (``ce.network``, ``ce.envs``, ...), are
imported on first use (PEP 562), so that a program that needs one part of the package does not
pay for the rest (numba, pymunk, pettingzoo's env classes).
"""

from __future__ import annotations

from .envs.registration import register_envs, register_on_import  # noqa: F401 (ce.register_envs)
from .lazy import TYPE_CHECKING, lazy_names

if TYPE_CHECKING:  # what type checkers and the API docs see; at run time: __getattr__ below
    from .envs import OperatorEnv, OperatorVectorEnv, env, parallel_env
    from .model import PAPER_ARMS, PAPER_THETA_HAT0, ArmParams
    from .network import PAPER_EDGES, Bernoulli, GilbertElliott, Jitter, Network, SwitchingNetwork
    from .scenarios import (
        PAPER_Q0,
        PRESETS,
        ROBUST,
        Scenario,
        paper_scenario,
        preset,
        register_scenario_preset,
        robust_scenario,
        tiled_scenario,
    )
    from .simulation import STATUSES, ClosedLoop, PDOperator, Trajectory, simulate

#: Where each public name is defined (imported from there on first use).
_HOMES = {
    "envs": ("OperatorEnv", "OperatorVectorEnv", "env", "parallel_env"),
    "model": ("PAPER_ARMS", "PAPER_THETA_HAT0", "ArmParams"),
    "network": ("PAPER_EDGES", "Bernoulli", "GilbertElliott", "Jitter", "Network", "SwitchingNetwork"),
    "scenarios": (
        "PAPER_Q0",
        "PRESETS",
        "ROBUST",
        "Scenario",
        "paper_scenario",
        "preset",
        "register_scenario_preset",
        "robust_scenario",
        "tiled_scenario",
    ),
    "simulation": ("STATUSES", "ClosedLoop", "PDOperator", "Trajectory", "simulate"),
}
_HOME = {name: module for module, names in _HOMES.items() for name in names}

register_on_import()

__version__ = "0.2.0.dev0"

__all__ = [
    "ArmParams",
    "PAPER_ARMS",
    "PAPER_THETA_HAT0",
    "PAPER_Q0",
    "PAPER_EDGES",
    "Network",
    "SwitchingNetwork",
    "Jitter",
    "Bernoulli",
    "GilbertElliott",
    "Scenario",
    "paper_scenario",
    "robust_scenario",
    "tiled_scenario",
    "preset",
    "PRESETS",
    "register_scenario_preset",
    "ROBUST",
    "ClosedLoop",
    "PDOperator",
    "Trajectory",
    "simulate",
    "STATUSES",
    "parallel_env",
    "env",
    "OperatorEnv",
    "OperatorVectorEnv",
]


__getattr__, __dir__ = lazy_names(__name__, globals(), _HOME, __all__)
