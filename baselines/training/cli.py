"""``consensus-env train``: the command line of :func:`baselines.training.run.train` and
:func:`~baselines.training.run.train_shared`.

The options parse syntax only; every value is checked by :class:`TrainConfig` or the env, before
anything is trained or written (an error is one line on stderr, exit status 2).  Importing this
module needs stable-baselines3 to be installed (the CLI says which extra to install otherwise)
but imports neither it nor torch; a run does.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

from consensus_env import backends
from consensus_env.files import atomic_write_bytes
from consensus_env.options import (
    ALPHA,
    CONFIG,
    CONTROLLER,
    KI,
    NO_PROGRESS,
    OUT,
    PLANT,
    SEED,
    SET,
    TARGET,
    WEIGHTS,
    add_fields,
)
from consensus_env.scenarios import configuration

from ..arguments import EVAL_SEED, SHIP, SUBSTEPS, TIMESTEPS, W_EFFORT, W_TRACK, arg_target
from ..policies.trained import MAX_MODEL_BYTES, MODELS_DIR, shipped_name
from .config import (
    CLI_ENV_OPTIONS,
    HYPERPARAMETERS,
    NOISE_PRESETS,
    TRAIN_ENV,
    TRAIN_SUBSTEPS,
    TRAIN_TARGET,
    TrainConfig,
)

if importlib.util.find_spec("stable_baselines3") is None:  # the CLI turns this into "install the extra"
    raise ModuleNotFoundError(
        "consensus-env train needs stable-baselines3: pip install 'consensus_env[train]'", name="stable_baselines3"
    )

__all__ = ["add_arguments", "config_from_args", "run"]


# --- command line ---------------------------------------------------------------------------------
def _arms(text: str) -> dict:
    try:
        arms = [int(a) for a in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--operators takes comma-separated arm indices, got {text!r}") from None
    return {f"operator_{a}": a for a in arms}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = TrainConfig()
    add_fields(parser, TrainConfig, ("algo",))
    ALPHA.add(parser, required=True)
    CONTROLLER.add(parser, default=d.controller)
    KI.add(parser)
    TIMESTEPS.add(parser, required=True)
    SEED.add(parser, required=True, help="seed of the model and of the training envs")
    OUT.add(parser, help="run directory (default runs/<run name>)")
    TARGET.add(
        parser,
        type=arg_target("--target", words=("random",)),
        default=None,
        metavar="X,Y|random",
        help=f"the operators' target (default: {TRAIN_TARGET}, a new one every episode; X,Y for a fixed one)",
    )
    parser.add_argument(
        "--noise",
        choices=NOISE_PRESETS,
        default=None,
        help="measurement noise of the arms: %(choices)s (paper: Sec. V-D's; default none)",
    )
    WEIGHTS.add(
        parser,
        help="reward-term weights during training (consensus_env.rewards.REWARD_TERMS: %(terms)s; a term not "
        "named keeps the env's default), for example effort=4e-3; --w-track and --w-effort are aliases of "
        "track and effort (giving a term both ways is an error)",
    )
    W_TRACK.add(parser)
    W_EFFORT.add(parser)
    CONFIG.add(parser, help="the training env's configuration: a named one (%(configs)s; default %(default)s) or a "
               "JSON file of Scenario fields")  # fmt: skip
    SET.add(parser)
    PLANT.add(
        parser, help=f"the arms' plant during training (default: {TRAIN_ENV['plant']}; evaluate's default is pymunk)"
    )
    SUBSTEPS.add(
        parser,
        help="plant steps per 5 ms control period (default: "
        + ", ".join(f"{n} on {p}" for p, n in TRAIN_SUBSTEPS.items())
        + ", else the scenario's 10); the analytic plant's RK4 is accurate to 1e-11 rad at 1 (docs/plants.md)",
    )
    parser.add_argument(
        "--operators",
        type=_arms,
        default=None,
        metavar="ARMS",
        help="comma-separated arm indices: train one shared policy for several operators "
        "on the PettingZoo env (default: one operator on arm 0, the Gymnasium env)",
    )
    parser.add_argument("--n-envs", type=int, default=None, help=f"env copies (default {d.n_envs}; 2 with --operators)")
    EVAL_SEED.add(parser, default=d.eval_seed)
    add_fields(parser, TrainConfig, ("eval_episodes", *HYPERPARAMETERS))
    NO_PROGRESS.add(parser)
    SHIP.add(
        parser,
        help="copy the model to baselines/models/<algo>_<controller>_alpha<A>[_KI<K>].json|zip (must be < 2 MB)",
    )


def config_from_args(args) -> TrainConfig:
    """The :class:`TrainConfig` of parsed ``consensus-env train`` arguments."""
    env_kwargs = {k: getattr(args, k) for k in CLI_ENV_OPTIONS if getattr(args, k) is not None}
    fields = {**configuration(args.config), **(args.set or {})}  # Scenario fields of the training env
    both = sorted(set(fields) & set(env_kwargs))
    if both:
        raise ValueError(f"{both[0]} is given by --config/--set and by {CLI_ENV_OPTIONS[both[0]]}: give it once")
    env_kwargs = {**fields, **env_kwargs}
    n_envs = args.n_envs or (TrainConfig.n_envs if args.operators is None else 2)
    return TrainConfig(
        algo=args.algo,
        alpha=args.alpha,
        controller=args.controller,
        KI=args.KI,
        timesteps=args.timesteps,
        seed=args.seed,
        n_envs=n_envs,
        eval_episodes=args.eval_episodes,
        eval_seed=args.eval_seed,
        operators=args.operators,
        env_kwargs=env_kwargs,
        weights=args.weights or {},
        **{k: getattr(args, k) for k in HYPERPARAMETERS},
    )


def run(args) -> int:
    """Train; print the run's summary (and ship the model with ``--ship``).  Exit 2 on a usage
    problem (one line on stderr), before anything is trained or written."""
    prog = "consensus-env train"
    if args.ship and args.operators is not None:
        print(f"{prog}: --ship is for single-operator models (no --operators)", file=sys.stderr)
        return 2
    from .run import train_config

    try:
        result = train_config(config_from_args(args), args.out, progress=not args.no_progress)
    except (ValueError, FileNotFoundError, ImportError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    f, pd = result["final_eval"], result["pd_reference"]
    print(
        f"{result['run_name']}: {result['timesteps_done']} steps in {result['train_seconds']:.0f} s "
        f"({result['steps_per_second']:.0f} steps/s)"
    )
    print(
        f"  held-out seeds {result['eval_seeds'][0]}..{result['eval_seeds'][-1]}: "
        f"return {f['mean_return']:.4f} ± {f['std_return']:.4f}, effort_l2 {f['mean_effort_l2']:.1f}, "
        f"final distance {f['mean_final_distance']:.4f} m"
    )
    print(
        f"  PD operator:  return {pd['mean_return']:.4f} ± {pd['std_return']:.4f}, effort_l2 "
        f"{pd['mean_effort_l2']:.1f}, final distance {pd['mean_final_distance']:.4f} m"
    )
    for name, p in result["files"].items():
        print(f"  {name}: {p}")
    if args.ship:
        src = Path(result["files"]["model"])  # model.json (cmaes) or model.zip (SB3)
        size = src.stat().st_size
        if size >= MAX_MODEL_BYTES:
            print(f"{prog}: not shipped: {src} is {size} bytes (limit {MAX_MODEL_BYTES})", file=sys.stderr)
            return 1
        dest = backends.prepare_output_file(
            MODELS_DIR / shipped_name(args.algo, args.controller, args.alpha, args.KI), "ship"
        )
        atomic_write_bytes(dest, src.read_bytes())
        print(f"  shipped: {dest} ({size} bytes)")
    return 0
