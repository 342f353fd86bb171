"""The settings of one ``consensus-env benchmark`` run: :class:`BenchmarkConfig`, one typed record
whose fields are the command's options (:func:`consensus_env.options.add_fields` builds them, in
field order, from each field's default and ``metadata``: the shared option it is, its help, its
argparse type), and :meth:`BenchmarkConfig.kwargs`, the keyword arguments of
:func:`baselines.experiments.benchmark.benchmark` it stands for.  Re-exported by
:mod:`baselines.experiments.benchmark`.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field

from consensus_env.options import (
    ADDRESS,
    BACKEND,
    CERTIFICATES,
    NO_FIGURES,
    NO_PROGRESS,
    OUT,
    PLANT,
    QUICK,
    SEED,
    TARGET,
    WEIGHTS,
    WORKERS,
    record_from_args,
)
from consensus_env.scenarios import CONFIGURATIONS

from ..arguments import DURATION, EPISODES, NETWORK, arg_float, arg_int, arg_target
from .cells import CONFIGS, DEFAULT_EPISODES, OPERATORS, check_duration, check_joint_pd_KDs, check_operators
from .evaluate_config import check_episodes, check_seed

__all__ = ["BenchmarkConfig", "config_from_args", "DEFAULT_OUT"]

#: The benchmark's output directory unless told otherwise.
DEFAULT_OUT = "benchmark_out"


def _arg_operators(text: str) -> tuple[str, ...]:
    """argparse type of ``--operators``: comma-separated names, checked by :func:`check_operators`."""
    try:
        return check_operators(tuple(o.strip() for o in text.split(",") if o.strip()))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--operators: {exc}") from None


def _arg_joint_pd(text: str) -> tuple[float, ...]:
    """argparse type of ``--joint-pd``: comma-separated dampings, checked by :func:`check_joint_pd_KDs`."""
    try:
        return check_joint_pd_KDs(tuple(float(v) for v in text.split(",") if v.strip()))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--joint-pd: {exc}") from None


def _arg_configs(text: str) -> tuple[str, ...]:
    """argparse type of ``--configs``: comma-separated names of :data:`~consensus_env.scenarios.CONFIGURATIONS`
    (read when the option is parsed)."""
    configs = tuple(c.strip() for c in text.split(",") if c.strip())
    if not configs or any(c not in CONFIGURATIONS for c in configs):
        raise argparse.ArgumentTypeError(
            f"configs must be a comma-separated list from {list(CONFIGURATIONS)}, got {text!r}"
        )
    return configs


@dataclass(frozen=True)
class BenchmarkConfig:
    """The options of one ``consensus-env benchmark`` run, one field each (its ``metadata`` is its
    help), with the defaults of :func:`~baselines.experiments.benchmark.benchmark`.  The values are
    checked where they are used (the benchmark and its grid), as a Python call checks them; the
    command line's types check the syntax and apply the same owners' rules first.  None in
    ``episodes``, ``duration``, ``configs`` and ``operators``: the sweep's default, or with
    ``quick`` :data:`~baselines.experiments.benchmark.QUICK`'s.  The fields are named after the
    options (``out``, ``joint_pd``, ``no_figures``, ``no_progress``); :meth:`kwargs` names them
    as the benchmark does."""

    quick: bool = field(
        default=False,
        metadata={
            "option": QUICK,
            "help": "reduced grid: alpha in {10, 0.05, 0}, KI in {10, 0}, zero and PD operators, "
            "1 episode of 10 s (a smoke test; what CI runs)",
        },
    )
    out: str = field(
        default=DEFAULT_OUT,
        metadata={
            "option": OUT,
            "help": "output directory; finished cells in DIR/cells are reused (default: %(default)s)",
        },
    )
    backend: str = field(default="local", metadata={"option": BACKEND})
    address: str | None = field(default=None, metadata={"option": ADDRESS})
    episodes: int | None = field(
        default=None,
        metadata={
            "option": EPISODES,
            "type": arg_int("--episodes", check_episodes),
            "help": f"episodes (seeds) per cell (default {DEFAULT_EPISODES}; --quick: 1)",
        },
    )
    seed: int = field(
        default=0,
        metadata={
            "option": SEED,
            "type": arg_int("--seed", check_seed),
            "help": "seed of the first episode of every cell (default 0)",
        },
    )
    duration: float | None = field(
        default=None,
        metadata={
            "option": DURATION,
            "type": arg_float("--duration", check_duration),
            "help": "episode length after the warm-up, s (default: the env's 30; --quick: 10)",
        },
    )
    target: str | tuple = field(
        default="paper",
        metadata={
            "option": TARGET,
            "type": arg_target("--target"),
            "help": "'paper' (x_h = (2.6, 0.9), default), 'random' (one per seed) or X,Y in metres",
        },
    )
    plant: str | None = field(default=None, metadata={"option": PLANT})
    network: str = field(default="paper", metadata={"option": NETWORK})
    configs: tuple[str, ...] | None = field(
        default=None,
        metadata={
            "type": _arg_configs,
            "help": f"comma-separated configurations from %(configs)s (default: {','.join(CONFIGS)}; "
            "--quick: paper); the robust one runs the zero and PD operators",
            "lists": {"configs": CONFIGURATIONS},
        },
    )
    operators: tuple[str, ...] | None = field(
        default=None,
        metadata={
            "type": _arg_operators,
            "help": "comma-separated operators from %(operators)s (default: zero,pd,proportional and trained where "
            "a model ships; --quick: zero,pd); cmaes, ppo and sac run that algorithm's shipped models where they "
            "ship",
            "lists": {"operators": OPERATORS},
        },
    )
    joint_pd: tuple[float, ...] = field(
        default=(),
        metadata={
            "metavar": "KD,KD,...",
            "type": _arg_joint_pd,
            "help": "also run Remark 5's PD teleoperator (teleoperator_scenario, 0.5 s delays, K_P = 20) at these "
            "dampings K_D (each > 10, the preset's delay condition), paper configuration, in the same table",
        },
    )
    certificates: bool = field(
        default=False,
        metadata={
            "option": CERTIFICATES,
            "help": "also measure every episode's gain certificates and add the worst measured/bound per cell to "
            "the table (re-runs every episode with every period recorded: about 3.3 times the cost; most bounds "
            "need --plant analytic); a ratio above 1 exits 1",
        },
    )
    weights: Mapping | None = field(
        default=None,
        metadata={
            "option": WEIGHTS,
            "help": "reward-term weights of every cell (consensus_env.rewards.REWARD_TERMS: %(terms)s; a term not "
            "named keeps its default), for example effort=4e-3: they move the returns only; cells of other weights "
            "are recomputed",
        },
    )
    workers: int | None = field(default=None, metadata={"option": WORKERS})
    no_figures: bool = field(default=False, metadata={"option": NO_FIGURES})
    no_progress: bool = field(default=False, metadata={"option": NO_PROGRESS})

    def kwargs(self) -> dict:
        """The keyword arguments of :func:`~baselines.experiments.benchmark.benchmark` this record
        stands for (``out_dir``, ``joint_pd_KDs``, ``figures`` and ``progress`` for the fields
        ``out``, ``joint_pd``, ``no_figures`` and ``no_progress``; every other field by its name)."""
        own = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        renamed = {
            "out_dir": own.pop("out"),
            "joint_pd_KDs": own.pop("joint_pd"),
            "figures": not own.pop("no_figures"),
            "progress": not own.pop("no_progress"),
        }
        return {**renamed, **own}


def config_from_args(args: argparse.Namespace) -> BenchmarkConfig:
    """The :class:`BenchmarkConfig` of parsed ``consensus-env benchmark`` arguments."""
    return record_from_args(BenchmarkConfig, args)
