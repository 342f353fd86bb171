"""Operator environments: PettingZoo ParallelEnv and AEC view, Gymnasium env and vector env."""

from .gym_env import OperatorEnv, OperatorVectorEnv
from .parallel import ConsensusOperatorParallelEnv, env, parallel_env, raw_env
from .registration import GYM_ID, GYM_ID_V0, register_envs

__all__ = [
    "OperatorEnv",
    "OperatorVectorEnv",
    "ConsensusOperatorParallelEnv",
    "parallel_env",
    "env",
    "raw_env",
    "register_envs",
    "GYM_ID",
    "GYM_ID_V0",
]
