"""Operator environments: PettingZoo ParallelEnv and AEC view, Gymnasium env and vector env.

The env classes are imported on first use (PEP 562): ``import consensus_env`` needs only
:mod:`.registration` (the ids and string entry points)."""

from __future__ import annotations

from ..lazy import TYPE_CHECKING, lazy_names
from .registration import GYM_ID, GYM_ID_V0, register_envs

if TYPE_CHECKING:
    from .gym_env import OperatorEnv, OperatorVectorEnv
    from .parallel import ConsensusOperatorParallelEnv, env, parallel_env, raw_env
    from .trajectories import episode_trajectory

#: Where each env name is defined (imported from there on first use).
_HOME = {
    "OperatorEnv": "gym_env",
    "OperatorVectorEnv": "gym_env",
    "ConsensusOperatorParallelEnv": "parallel",
    "parallel_env": "parallel",
    "env": "parallel",
    "raw_env": "parallel",
    "episode_trajectory": "trajectories",
}

__all__ = [
    "OperatorEnv",
    "OperatorVectorEnv",
    "ConsensusOperatorParallelEnv",
    "parallel_env",
    "env",
    "raw_env",
    "episode_trajectory",
    "register_envs",
    "GYM_ID",
    "GYM_ID_V0",
]


__getattr__, __dir__ = lazy_names(__name__, globals(), _HOME, __all__)
