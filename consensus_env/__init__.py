"""consensus_env: the observer-based adaptive task-space consensus controller of the paper,
simulated on pymunk arms, with operator environments for RL.

    import consensus_env as ce
    traj = ce.simulate(ce.paper_scenario(), duration=40.0)
"""

from .envs import OperatorEnv, OperatorVectorEnv, env, parallel_env, register_envs
from .model import PAPER_ARMS, PAPER_THETA_HAT0, ArmParams
from .network import PAPER_EDGES, Bernoulli, GilbertElliott, Jitter, Network, SwitchingNetwork
from .scenarios import PAPER_Q0, PRESETS, ROBUST, Scenario, paper_scenario, preset, robust_scenario, tiled_scenario
from .simulation import STATUSES, ClosedLoop, PDOperator, Trajectory, simulate

register_envs()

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
