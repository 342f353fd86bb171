"""The settings of one ``consensus-env evaluate`` run: :class:`EvaluateConfig`, one typed record
whose fields are the command's options (:func:`consensus_env.options.add_fields` builds them,
in field order, from each field's default and ``metadata``: the shared option it is, its help,
its argparse type), and the checks of the evaluation's own arguments (episodes, seed) that the
record's types apply.  Re-exported by :mod:`baselines.experiments.evaluate`.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from dataclasses import dataclass, field

from consensus_env.options import (
    ALPHA,
    CERTIFICATES,
    CONFIG,
    CONTROLLER,
    JSON,
    KI,
    NO_PROGRESS,
    OUT,
    PLANT,
    RECORD,
    SEED,
    SET,
    TARGET,
    WEIGHTS,
    record_from_args,
)
from consensus_env.scenarios import CONFIGURATIONS

from ..arguments import (
    DURATION,
    EPISODES,
    MODEL,
    arg_float,
    arg_int,
    arg_target,
    check_env_option,
    check_int,
    check_scenario_field,
)
from ..policies import registry
from .operator_choice import HUMAN_PREFIX, OPERATORS, RECORDING_PREFIX

__all__ = ["EvaluateConfig", "config_from_args", "check_episodes", "check_seed"]


def check_episodes(episodes) -> int:
    """The number of episodes: an integer >= 1."""
    return check_int("episodes", episodes, 1)


def check_seed(seed) -> int:
    """A seed: an integer >= 0."""
    return check_int("seed", seed, 0)


def _check_alpha(v):
    return check_scenario_field("alpha", v)


def _check_KI(v):
    check_scenario_field("KI", v)
    return v


def _check_duration(v):
    return check_env_option("duration", v)


def _arg_operator(text: str) -> str:
    if text in OPERATORS or any(text.startswith(p) and len(text) > len(p) for p in (RECORDING_PREFIX, HUMAN_PREFIX)):
        return text
    raise argparse.ArgumentTypeError(
        f"operator must be one of {OPERATORS}, {RECORDING_PREFIX}DIR or {HUMAN_PREFIX}FILE, got {text!r}"
    )


@dataclass(frozen=True)
class EvaluateConfig:
    """The options of one ``consensus-env evaluate`` run, one field each (its ``metadata`` is its
    help).  The values are checked where they are used (:func:`~baselines.experiments.evaluate.evaluate`
    and the env), as a Python call checks them; the command line's types check the syntax and
    apply the same owners' rules first.  ``episodes`` and ``seed`` None: 10 episodes from seed 0,
    or a recording's own."""

    operator: str = field(
        metadata={
            "type": _arg_operator,
            "metavar": "OPERATOR",
            "help": f"the operator policy: one of %(operators)s, {RECORDING_PREFIX}DIR (a recorded episode, on its "
            f"own settings and seeds) or {HUMAN_PREFIX}FILE (a fitted human model)",
            "lists": {"operators": OPERATORS},
        }
    )
    alpha: float = field(
        metadata={
            "option": ALPHA,
            "type": arg_float("--alpha", _check_alpha),
            "help": "integral gain of eq. (6); 1/alpha is the manipulability index",
        }
    )
    controller: str = field(default="dynamic", metadata={"option": CONTROLLER})
    KI: float | None = field(
        default=None,
        metadata={
            "option": KI,
            "type": arg_float("--KI", _check_KI),
            "help": "PI servo integral gain (kinematic controller only; default 10)",
        },
    )
    plant: str | None = field(default=None, metadata={"option": PLANT})
    episodes: int | None = field(
        default=None,
        metadata={
            "option": EPISODES,
            "type": arg_int("--episodes", check_episodes),
            "help": "episodes (default 10; a recording: its own)",
        },
    )
    seed: int | None = field(
        default=None,
        metadata={
            "option": SEED,
            "type": arg_int("--seed", check_seed),
            "help": "seed of the first episode; episode k uses seed + k (default 0; a recording: its own)",
        },
    )
    target: str | tuple = field(
        default="paper",
        metadata={
            "option": TARGET,
            "type": arg_target("--target"),
            "help": "'paper' (x_h = (2.6, 0.9), default), 'random' (one per episode) or X,Y in metres",
        },
    )
    duration: float | None = field(
        default=None,
        metadata={
            "option": DURATION,
            "type": arg_float("--duration", _check_duration),
            "help": "episode length after the warm-up, s (default: the env's 30)",
        },
    )
    model: str | None = field(
        default=None,
        metadata={
            "option": MODEL,
            "help": "model file for a trained --operator (%(trained)s; default: the shipped one of the cell; SB3 "
            "files are pickles: load only files you trust)",
            "lists": {"trained": registry.registered_operators("trained")},
        },
    )
    algo: str | None = field(
        default=None,
        metadata={
            "choices": registry.TRAINED_ALGOS,
            "help": "with --operator trained: load the shipped model of this algorithm (default: the first shipped "
            f"of {', '.join(registry.TRAINED_ALGOS)}); the same as --operator ALGO",
        },
    )
    against: str | None = field(
        default=None,
        metadata={
            "metavar": "OPERATOR",
            "choices": OPERATORS,
            "help": "also evaluate this operator (%(choices)s; the shipped model of the cell for a trained one) on "
            "the same seeds and settings and report the paired difference operator - OPERATOR with its 95%% t "
            "confidence interval (the JSON gets keys 'against' and 'paired')",
        },
    )
    against_config: str | None = field(
        default=None,
        metadata={
            "metavar": "NAME|FILE",
            "help": "also evaluate under this configuration (%(configs)s, or a JSON file of Scenario fields; "
            "without --set) on the same seeds, the same operator (or --against's), and report the paired "
            "difference, each labelled with its configuration",
            "lists": {"configs": CONFIGURATIONS},
        },
    )
    config: str = field(default="paper", metadata={"option": CONFIG})
    set: Mapping | None = field(default=None, metadata={"option": SET})
    out: str | None = field(
        default=None,
        metadata={"option": OUT, "metavar": "FILE.json", "help": "also write the JSON result to this file"},
    )
    json: bool = field(default=False, metadata={"option": JSON})
    record: str | None = field(
        default=None,
        metadata={
            "option": RECORD,
            "help": "also record the episodes (a Minari dataset in DIR, replayable with consensus-env replay)",
        },
    )
    video: str | None = field(
        default=None, metadata={"metavar": "DIR", "help": "also write one MP4 per episode into DIR"}
    )
    weights: Mapping | None = field(default=None, metadata={"option": WEIGHTS})
    certificates: bool = field(default=False, metadata={"option": CERTIFICATES})
    no_progress: bool = field(default=False, metadata={"option": NO_PROGRESS})


def config_from_args(args: argparse.Namespace) -> EvaluateConfig:
    """The :class:`EvaluateConfig` of parsed ``consensus-env evaluate`` arguments."""
    return record_from_args(EvaluateConfig, args)
