"""Operators trained with stable-baselines3: the documented entry points, re-exported.

The code lives in :mod:`baselines.training` (settings, env adapters, callback, runs, command
line), :mod:`baselines.policies.trained` (loading models, the shipped ones) and
:mod:`baselines.experiments.evaluate` (the evaluation).  Importing this module needs
stable-baselines3 (the ``train`` extra); torch is imported on first use of the adapters or a run.
"""

from __future__ import annotations

import importlib.util

if importlib.util.find_spec("stable_baselines3") is None:
    raise ModuleNotFoundError(
        "baselines.sb3 needs stable-baselines3: pip install 'consensus_env[train]'", name="stable_baselines3"
    )

from consensus_env.envs import GYM_ID as ENV_ID  # noqa: E402

from .experiments.evaluate import evaluate  # noqa: E402
from .policies.trained import (
    ALGOS,
    MAX_MODEL_BYTES,
    METADATA_MEMBER,
    MODELS_DIR,
    TrainedPolicy,  # noqa: E402
    shipped_models,
    shipped_name,
    trained_policy,
)
from .training.cli import add_arguments, config_from_args, run  # noqa: E402
from .training.config import CLI_ENV_OPTIONS, EVAL_SEED, HYPERPARAMETERS, LR_SCHEDULES, TrainConfig  # noqa: E402
from .training.run import train, train_shared  # noqa: E402

__all__ = [  # noqa: F822 - make_vec_env, make_shared_vec_env and CSV_COLUMNS come from __getattr__
    "ALGOS",
    "TrainConfig",
    "train",
    "train_shared",
    "evaluate",
    "trained_policy",
    "shipped_models",
    "shipped_name",
    "TrainedPolicy",
    "make_vec_env",
    "make_shared_vec_env",
    "add_arguments",
    "run",
    "config_from_args",
    "HYPERPARAMETERS",
    "CSV_COLUMNS",
    "EVAL_SEED",
    "ENV_ID",
    "MODELS_DIR",
    "MAX_MODEL_BYTES",
    "METADATA_MEMBER",
    "CLI_ENV_OPTIONS",
    "LR_SCHEDULES",
]

_LAZY = {
    "make_vec_env": "baselines.training.adapters",
    "make_shared_vec_env": "baselines.training.adapters",
    "CSV_COLUMNS": "baselines.training.callbacks",
}


def __getattr__(name):  # the adapters and the callback import torch: only when asked for
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
