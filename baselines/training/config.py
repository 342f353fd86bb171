"""The settings of a training run: :class:`TrainConfig` (CleanRL style, every knob in one typed
record), the command line that reproduces it, and the names of its keyword arguments.  A
field's ``metadata`` is its ``consensus-env train`` help (:func:`consensus_env.options.add_fields`).

Needs neither stable-baselines3 nor torch.
"""

from __future__ import annotations

import math
import os
import shlex
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from types import MappingProxyType

import numpy as np

from consensus_env.envs import GYM_ID
from consensus_env.envs.core import SCENARIO_FIELDS
from consensus_env.envs.registration import PZ_ID
from consensus_env.rewards import aliases, check_weights
from consensus_env.scenarios import PAPER_NOISE

from ..policies.trained import ALGOS, BASES

__all__ = [
    "TrainConfig",
    "ALGOS",
    "BASES",
    "LR_SCHEDULES",
    "CLI_ENV_OPTIONS",
    "EVAL_SEED",
    "TRAIN_TARGET",
    "TRAIN_ENV",
    "TRAIN_SUBSTEPS",
    "CSV_COLUMNS",
    "TRAIN_SEED_LOW",
    "NOISE_PRESETS",
    "HYPERPARAMETERS",
    "split_kwargs",
    "evaluate_policy",
    "curve_row",
]

#: Env options the ``consensus-env train`` command line takes, with their flags.
CLI_ENV_OPTIONS = {
    "target": "--target",
    "w_track": "--w-track",
    "w_effort": "--w-effort",
    "plant": "--plant",
    "substeps": "--substeps",
    "noise": "--noise",
}
#: Named measurement noises of ``--noise`` (the env option ``noise``): the paper's Sec. V-D.
NOISE_PRESETS = {"paper": PAPER_NOISE}
#: The operators' target during training unless ``env_kwargs`` names one: a new random target
#: every episode (the task distribution; the env's own default is the paper's fixed target).
TRAIN_TARGET = "random"
#: Env options of every training run unless ``env_kwargs`` names them: random targets and the
#: analytic plant (about 10 times pymunk's agent steps per CPU second).  Held-out acceptance
#: (``consensus-env evaluate``, ``frontier``) runs on the env's own default, pymunk.
TRAIN_ENV = MappingProxyType({"target": TRAIN_TARGET, "plant": "analytic"})
#: Substeps per control period of a training run on these plants unless ``env_kwargs`` names
#: them (other plants: the env's default): the analytic plant's RK4 at one substep is within
#: 1e-11 rad of the reference integration.
TRAIN_SUBSTEPS = MappingProxyType({"analytic": 1})
#: Columns of ``learning_curve.csv`` (one row per evaluation).
CSV_COLUMNS = (
    "timesteps",
    "mean_return",
    "std_return",
    "mean_effort_l2",
    "std_effort_l2",
    "mean_final_distance",
    "std_final_distance",
    "train_return",
)
LR_SCHEDULES = ("constant", "linear")  # linear: from learning_rate down to 0 at the end of training
#: First held-out evaluation seed (never used for training).
EVAL_SEED = 10_000
#: ``algo="cmaes"`` draws its training episodes' seeds from [TRAIN_SEED_LOW, 2**31): never a
#: held-out seed (those must lie below it).
TRAIN_SEED_LOW = 1_000_000


def _check_ent_coef(value) -> None:
    """SAC's entropy coefficient as SB3 takes it: "auto" (learnt, from 1), "auto_<v>" (learnt,
    from v > 0) or a fixed v >= 0, written as text."""
    text = value if isinstance(value, str) else None
    number = text[5:] if text is not None and text.startswith("auto_") else text
    if text == "auto":
        return
    try:
        v = float(number)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and (v > 0 or (v == 0 and number == text))):
        raise ValueError(f"ent_coef must be 'auto', 'auto_<v>' (v > 0) or a number >= 0 as text, got {value!r}")


def _is_literal(value) -> bool:
    """Whether ``repr(value)`` reads back as ``value`` (``--set``'s Python literals)."""
    import ast

    try:
        return ast.literal_eval(repr(value)) == value
    except (ValueError, SyntaxError):
        return False


# --- configuration ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrainConfig:
    """Settings of one training run (CleanRL style: every knob in one typed record).

    ``operators`` None trains one operator on the Gymnasium env; a mapping agent -> arm trains
    a shared policy on the PettingZoo env (one SB3 env slot per agent and env copy).
    ``n_envs`` is the number of env copies.  ``env_kwargs`` are further env options (target,
    duration, w_effort, ...); unknown names raise ValueError when the env is built.
    ``n_steps`` and ``batch_size`` are PPO's rollout length per copy and minibatch size; SAC
    uses ``batch_size``, a replay buffer of ``timesteps`` transitions, ``gradient_steps``
    updates per step of the ``n_envs`` copies and the entropy coefficient ``ent_coef`` (text
    as SB3 takes it: "auto", "auto_<initial value>" or a fixed number; SAC only, like
    ``gradient_steps``).  Unless ``env_kwargs`` names them, the env options of
    :data:`TRAIN_ENV` apply (random targets, the analytic plant) and, on a plant of
    :data:`TRAIN_SUBSTEPS`, its substeps (the analytic plant: 1).  ``base`` ("pd", default,
    or "none"): the model's action is added to the paper's PD operator (a residual: at zero it
    is PD; PPO and SAC start with a zeroed last layer), or is the operator's action.
    ``popsize`` and ``sigma0``: CMA-ES's candidates per generation and initial step
    (``algo="cmaes"`` only; ``n_envs`` is then the number of episodes every candidate runs per
    generation).  Unless ``env_kwargs`` names a target, training uses :data:`TRAIN_TARGET`
    (random).  ``init`` (a model
    zip of the same algo) warm-starts the run from that model (fine-tuning).  From the file: the
    network weights and learnt action std (``net_arch`` and ``log_std_init`` must match the
    model's), the optimizer state, and the algorithm settings this record does not set (PPO's
    n_epochs, ent_coef, vf_coef, max_grad_norm; SAC's tau, train_freq, gradient_steps and
    entropy coefficient).  From this record: learning rate and schedule, gamma, batch_size,
    seed, gSDE, PPO's n_steps and gae_lambda (clip_range is SB3's 0.2), SAC's buffer_size and
    learning_starts, the env and reward normalisation (restarted).  The file's sha256 goes into
    ``settings.json``.  ``weights`` are the reward terms' weights of the training env and its
    evaluations (a mapping term -> weight over the env's defaults, checked by
    :func:`consensus_env.rewards.check_weights`; ``w_track``/``w_effort`` in ``env_kwargs``
    are their aliases, and a term given both ways is a ValueError naming both)."""

    algo: str = field(
        default="ppo",
        metadata={
            "help": "cmaes: a linear correction of the PD operator by CMA-ES (what the shipped operators are); ppo (default), sac: stable-baselines3",
            "choices": ALGOS,
        },
    )
    alpha: float = 0.05
    controller: str = "dynamic"
    KI: float | None = None
    timesteps: int = 100_000
    seed: int = 0
    n_envs: int = 16
    eval_episodes: int = field(default=16, metadata={"help": "held-out episodes per evaluation"})
    eval_seed: int = EVAL_SEED
    n_evals: int = field(default=10, metadata={"help": "evaluations during training"})
    learning_rate: float = field(
        default=3e-4, metadata={"help": "the optimizer's learning rate (at the start, with the linear schedule)"}
    )
    lr_schedule: str = field(
        default="constant",
        metadata={"help": "constant, or linear decay to 0 over the training", "choices": LR_SCHEDULES},
    )
    gamma: float = field(default=0.99, metadata={"help": "discount factor"})
    net_arch: tuple[int, ...] = field(default=(64, 64), metadata={"help": "hidden layer widths", "metavar": "W,W"})
    log_std_init: float = field(default=-2.5, metadata={"help": "initial log std of the actions"})
    n_steps: int = field(default=256, metadata={"help": "PPO rollout length per env copy"})
    batch_size: int = field(default=1024, metadata={"help": "PPO's minibatch size, SAC's batch size"})
    gae_lambda: float = field(default=0.95, metadata={"help": "PPO's GAE lambda"})
    normalize_obs: bool = field(
        default=True,
        metadata={"help": "normalise observations with running statistics (shipped inside the model zip)"},
    )
    normalize_reward: bool = field(
        default=True, metadata={"help": "scale rewards by a running estimate of the return's std (training only)"}
    )
    sde_sample_freq: int = field(
        default=0, metadata={"help": "> 0: generalised state-dependent exploration (gSDE), noise redrawn every N steps"}
    )
    operators: Mapping | None = None
    env_kwargs: Mapping = field(default_factory=dict)
    weights: Mapping = field(
        default_factory=dict,
        metadata={
            "help": "the reward terms' weights during training and its evaluations (a term not named keeps "
            "the env's default; w_track and w_effort in env_kwargs are aliases of track and effort)"
        },
    )
    init: str | None = field(
        default=None,
        metadata={
            "help": "warm-start from this model (same algo; fine-tuning): its network and action std, this command's other settings. A pickle: only files you trust",
            "metavar": "MODEL.zip",
        },
    )
    base: str = field(
        default="pd",
        metadata={
            "help": "pd: the model's action corrects the paper's PD operator (starts as PD; default); cmaes: it corrects "
            "the cell's shipped CMA-ES operator (starts as it); none: the model acts alone",
            "choices": BASES,
        },
    )
    popsize: int = field(default=12, metadata={"help": "cmaes: candidates per generation"})
    sigma0: float = field(default=0.5, metadata={"help": "cmaes: initial step size"})
    ent_coef: str = field(
        default="auto_0.01",
        metadata={"help": "sac: entropy coefficient, 'auto' (learnt from 1), 'auto_V' (learnt from V) or a fixed V"},
    )
    gradient_steps: int = field(default=1, metadata={"help": "sac: gradient steps per step of the env copies"})

    def __post_init__(self):
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; choose from {list(ALGOS)}")
        if self.base not in BASES:
            raise ValueError(f"base must be one of {list(BASES)}, got {self.base!r}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {list(LR_SCHEDULES)}, got {self.lr_schedule!r}")
        for name in (
            "timesteps",
            "n_envs",
            "eval_episodes",
            "n_evals",
            "n_steps",
            "batch_size",
            "popsize",
            "gradient_steps",
        ):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        for name in ("seed", "eval_seed", "sde_sample_freq"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {v!r}")
        for name in ("alpha", "learning_rate", "gamma", "gae_lambda", "log_std_init", "sigma0") + (
            ("KI",) if self.KI is not None else ()
        ):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.integer, np.floating)) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
        for name in ("gamma", "gae_lambda"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)!r}")
        for name in ("normalize_obs", "normalize_reward"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        arch = tuple(self.net_arch)
        if not arch or not all(isinstance(w, (int, np.integer)) and w >= 1 for w in arch):
            raise ValueError(f"net_arch must be a non-empty sequence of positive layer widths, got {self.net_arch!r}")
        object.__setattr__(self, "net_arch", tuple(int(w) for w in arch))
        if self.algo != "cmaes":
            for name in ("popsize", "sigma0"):
                if getattr(self, name) != getattr(TrainConfig, name):
                    raise ValueError(f"{name} applies only to algo 'cmaes', got {name}={getattr(self, name)!r}")
        if self.algo != "sac":
            for name in ("ent_coef", "gradient_steps"):
                if getattr(self, name) != getattr(TrainConfig, name):
                    raise ValueError(f"{name} applies only to algo 'sac', got {name}={getattr(self, name)!r}")
        _check_ent_coef(self.ent_coef)
        if self.algo == "cmaes":
            if not self.sigma0 > 0:
                raise ValueError(f"sigma0 must be > 0, got {self.sigma0!r}")
            if self.popsize < 2:
                raise ValueError(f"popsize must be >= 2 (CMA-ES ranks candidates), got {self.popsize!r}")
            if self.operators is not None:
                raise ValueError("algo 'cmaes' trains one operator: operators must be None (use ppo or sac)")
            if self.init is not None:
                raise ValueError("init (an SB3 warm start) applies only to ppo and sac, not cmaes")
            if self.base != "pd":
                raise ValueError("algo 'cmaes' learns a correction of the PD operator: base must be 'pd'")
        for name in ("alpha", "learning_rate", "gamma", "gae_lambda", "log_std_init", "sigma0"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if self.KI is not None:
            object.__setattr__(self, "KI", float(self.KI))
        train, held = self.train_seeds, self.eval_seeds
        overlap = max(train.start, held.start) < min(train.stop, held.stop)  # both are ranges
        if self.algo == "cmaes" and self.eval_seeds[-1] >= TRAIN_SEED_LOW:
            raise ValueError(
                f"held-out evaluation seeds {self.eval_seeds[0]}..{self.eval_seeds[-1]} reach cmaes's training "
                f"seeds (from {TRAIN_SEED_LOW}); choose eval_seed + eval_episodes <= {TRAIN_SEED_LOW}"
            )
        if overlap and self.algo != "cmaes":
            raise ValueError(
                f"training seeds {self.train_seeds[0]}..{self.train_seeds[-1]} overlap the held-out "
                f"evaluation seeds {self.eval_seeds[0]}..{self.eval_seeds[-1]}; change seed or eval_seed"
            )
        if self.operators is not None:
            object.__setattr__(self, "operators", dict(self.operators))
        if self.init is not None:
            if not isinstance(self.init, (str, os.PathLike)) or not str(self.init):
                raise ValueError(f"init must be the path of a model zip, got {self.init!r}")
            object.__setattr__(self, "init", os.fspath(self.init))
        object.__setattr__(self, "env_kwargs", dict(self.env_kwargs))
        noise = self.env_kwargs.get("noise")
        if isinstance(noise, str) and noise not in NOISE_PRESETS:
            raise ValueError(
                f"noise must be one of {list(NOISE_PRESETS)} or (sigma_q, sigma_dq, sigma_x), got {noise!r}"
            )
        clash = sorted({"alpha", "controller", "KI", "operators", "robot", "weights"} & set(self.env_kwargs))
        if clash:
            raise ValueError(f"give {clash} as arguments of their own, not in env_kwargs")
        # the reward registry's rule: known terms, valid weights, no weight given with its alias too
        names = aliases()
        check_weights(self.weights, **{k: v for k, v in self.env_kwargs.items() if k in names})
        object.__setattr__(self, "weights", {k: float(v) for k, v in self.weights.items()})

    @property
    def n_agents(self) -> int:
        return 1 if self.operators is None else len(self.operators)

    @property
    def train_seeds(self) -> range:
        """SB3 algorithms: seeds of the first episode of each env slot (later episodes continue
        their generator).  ``cmaes`` draws a new set of ``n_envs`` episode seeds every generation
        from a generator seeded by ``seed``, all in [:data:`TRAIN_SEED_LOW`, 2**31); this is
        that range."""
        if self.algo == "cmaes":
            return range(TRAIN_SEED_LOW, 2**31)
        return range(self.seed, self.seed + self.n_envs * self.n_agents)

    @property
    def eval_seeds(self) -> range:
        return range(self.eval_seed, self.eval_seed + self.eval_episodes)

    @property
    def eval_every(self) -> int:
        return max(1, self.timesteps // self.n_evals)

    def env_options(self) -> dict:
        """Keyword arguments of the env: alpha, controller, KI (when set) and ``env_kwargs``."""
        opts = {"alpha": self.alpha, "controller": self.controller, **TRAIN_ENV}
        if self.KI is not None:
            opts["KI"] = self.KI
        env = {**opts, **self.env_kwargs}
        if "substeps" not in env and env["plant"] in TRAIN_SUBSTEPS:
            env["substeps"] = TRAIN_SUBSTEPS[env["plant"]]
        if isinstance(env.get("noise"), str):
            env["noise"] = NOISE_PRESETS[env["noise"]]
        if self.weights:
            env["weights"] = dict(self.weights)
        return env

    @property
    def run_name(self) -> str:
        """CleanRL-style name: env, algorithm, controller settings, seed."""
        version = (GYM_ID if self.operators is None else PZ_ID).rsplit("-", 1)[-1]
        env = f"Operator-{version}" if self.operators is None else f"OperatorParallel-{version}-{self.n_agents}ops"
        ctrl = f"{self.controller}__alpha{self.alpha:g}" + ("" if self.KI is None else f"__KI{self.KI:g}")
        return f"{env}__{self.algo}__{ctrl}__seed{self.seed}"

    def command(self, out) -> str | None:
        """The ``consensus-env train`` command that reproduces this run (None if it has env
        options the command line does not take: the flags of :data:`CLI_ENV_OPTIONS`, and
        Scenario fields as ``--set NAME=VALUE`` where VALUE is a Python literal)."""
        sets = {k: v for k, v in self.env_kwargs.items() if k not in CLI_ENV_OPTIONS}
        if any(k not in SCENARIO_FIELDS or not _is_literal(v) for k, v in sets.items()):
            return None
        default = TrainConfig()
        parts = [
            "consensus-env train",
            f"--algo {self.algo}",
            f"--alpha {self.alpha:g}",
            f"--timesteps {self.timesteps}",
            f"--seed {self.seed}",
        ]
        if self.controller != default.controller:
            parts.append(f"--controller {self.controller}")
        if self.KI is not None:
            parts.append(f"--KI {self.KI:g}")
        if self.operators is not None:
            parts.append("--operators " + ",".join(str(a) for a in self.operators.values()))
        flags = {
            "n_envs": "--n-envs",
            "eval_episodes": "--eval-episodes",
            "eval_seed": "--eval-seed",
            "n_evals": "--n-evals",
            "learning_rate": "--learning-rate",
            "lr_schedule": "--lr-schedule",
            "gamma": "--gamma",
            "log_std_init": "--log-std-init",
            "n_steps": "--n-steps",
            "batch_size": "--batch-size",
            "gae_lambda": "--gae-lambda",
            "sde_sample_freq": "--sde-sample-freq",
            "base": "--base",
            "popsize": "--popsize",
            "sigma0": "--sigma0",
            "ent_coef": "--ent-coef",
            "gradient_steps": "--gradient-steps",
        }
        for name, flag in flags.items():
            if getattr(self, name) != getattr(default, name):
                parts.append(
                    f"{flag} {getattr(self, name):.12g}"
                    if isinstance(getattr(self, name), float)
                    else f"{flag} {getattr(self, name)}"
                )
        if self.net_arch != default.net_arch:
            parts.append("--net-arch " + ",".join(str(w) for w in self.net_arch))
        for name in ("normalize_obs", "normalize_reward"):
            if getattr(self, name) != getattr(default, name):
                flag = name.replace("_", "-")
                parts.append(f"--{flag}" if getattr(self, name) else f"--no-{flag}")
        if isinstance(self.env_kwargs.get("target"), Mapping):
            return None  # per-agent targets: no --target for them
        noise = self.env_kwargs.get("noise")
        if noise is not None and noise != "paper" and tuple(noise) != PAPER_NOISE:
            return None  # only the named noise has a flag value
        for name, value in self.env_kwargs.items():
            if name in sets:
                parts.append("--set " + shlex.quote(f"{name}={value!r}"))
                continue
            if name == "noise":
                value = "paper"
            if name == "target":
                value = value if isinstance(value, str) else ",".join(f"{float(v):g}" for v in value)
            parts.append(f"{CLI_ENV_OPTIONS[name]} {value}")
        if self.weights:
            parts.append("--weights " + ",".join(f"{k}={v:.12g}" for k, v in self.weights.items()))
        if self.init is not None:
            parts.append(f"--init {shlex.quote(self.init)}")
        parts.append(f"--out {shlex.quote(os.fspath(out))}")
        return " ".join(parts)

    def to_json(self) -> dict:
        d = asdict(self)
        d["net_arch"] = list(self.net_arch)
        d["env_kwargs"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.env_kwargs.items()}
        if not self.weights:  # the record of a run at the env's weights reads as it did before the field
            del d["weights"]
        return d


HYPERPARAMETERS = (
    "n_evals",
    "learning_rate",
    "lr_schedule",
    "gamma",
    "gae_lambda",
    "net_arch",
    "log_std_init",
    "n_steps",
    "batch_size",
    "normalize_obs",
    "normalize_reward",
    "sde_sample_freq",
    "init",
    "base",
    "popsize",
    "sigma0",
    "ent_coef",
    "gradient_steps",
)


def split_kwargs(kwargs: dict) -> tuple[dict, dict]:
    """``kwargs`` split into :class:`TrainConfig` fields (:data:`HYPERPARAMETERS`) and env options."""
    hyper = {k: kwargs[k] for k in HYPERPARAMETERS if k in kwargs}
    if "net_arch" in hyper:
        hyper["net_arch"] = tuple(hyper["net_arch"])
    return hyper, {k: v for k, v in kwargs.items() if k not in hyper}


def curve_row(timesteps: int, summary: dict, train_return: float) -> dict:
    """One learning-curve row (:data:`CSV_COLUMNS` and the failures) from an evaluation summary."""
    return {
        "timesteps": int(timesteps),
        **{k: summary[k] for k in CSV_COLUMNS[1:-1]},
        "train_return": train_return,
        "failures": summary["failures"],
    }


def evaluate_policy(policy, cfg: TrainConfig) -> dict:
    """:func:`~baselines.experiments.evaluate.evaluate` of ``policy`` on ``cfg``'s held-out seeds
    and env (the Gymnasium env, or the PettingZoo env of ``cfg.operators``)."""
    from ..experiments.evaluate import evaluate

    return evaluate(policy, seeds=cfg.eval_seeds, operators=cfg.operators, **cfg.env_options())
