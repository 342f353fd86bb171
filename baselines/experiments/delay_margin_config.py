"""The settings of one ``consensus-env delay-margin`` run: :class:`DelayMarginConfig`, one typed
record whose fields are the command's options (:func:`consensus_env.options.add_fields` builds
them, in field order, from each field's default and ``metadata``: the shared option it is, its
help, its argparse type), and :meth:`DelayMarginConfig.kwargs`, the keyword arguments of
:func:`baselines.experiments.delay_margin.study` it stands for; with the study's defaults
(:data:`DEFAULTS`, :data:`DEFAULT_OUT`).  Re-exported by :mod:`baselines.experiments.delay_margin`.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field

from consensus_env.cell import ALPHAS, KIS
from consensus_env.options import (
    ADDRESS,
    BACKEND,
    NO_FIGURES,
    NO_PROGRESS,
    OUT,
    PLANT,
    SEED,
    WORKERS,
    arg_float_list,
    record_from_args,
    typed,
)

from ..arguments import DURATION, EPISODES

__all__ = ["DelayMarginConfig", "config_from_args", "DEFAULTS", "DEFAULT_OUT"]

#: The study's defaults (seconds and metres).
DEFAULTS = dict(
    episodes=4, seed=0, plant="analytic", duration=20.0, window=5.0, tol=2.0, max_delay=1.0, resolution=0.005, lag=0.1
)
#: The study's output directory unless told otherwise.
DEFAULT_OUT = "delay_margin_out"


def _parse_labels(text: str) -> tuple[str, ...]:
    """``"dynamic_alpha-10,kinematic_alpha-0_KI-10"`` -> the labels (blank items left out)."""
    return tuple(c for c in text.split(",") if c)


@dataclass(frozen=True)
class DelayMarginConfig:
    """The options of one ``consensus-env delay-margin`` run, one field each (its ``metadata`` is
    its help), with the defaults of :func:`~baselines.experiments.delay_margin.study`.  The values
    are checked where they are used (the study), as a Python call checks them; the command line's
    types check the syntax.  The fields are named after the options (``no_figures``,
    ``no_progress``); :meth:`kwargs` names them as the study does."""

    alphas: tuple[float, ...] = field(
        default=ALPHAS, metadata={"type": arg_float_list("--alphas", tuple), "help": "dynamic alphas"}
    )
    KIs: tuple[float, ...] = field(
        default=KIS, metadata={"type": arg_float_list("--KIs", tuple), "help": "kinematic KIs"}
    )
    episodes: int = field(
        default=DEFAULTS["episodes"], metadata={"option": EPISODES, "help": "seeds per probe (default %(default)s)"}
    )
    seed: int = field(default=DEFAULTS["seed"], metadata={"option": SEED})
    plant: str = field(
        default=DEFAULTS["plant"], metadata={"option": PLANT, "help": "the bisection's plant (default: %(default)s)"}
    )
    duration: float = field(
        default=DEFAULTS["duration"],
        metadata={"option": DURATION, "help": "episode length after the warm-up, s (default %(default)s)"},
    )
    window: float = field(default=DEFAULTS["window"], metadata={"help": "settling window, s (default %(default)s)"})
    tol: float = field(default=DEFAULTS["tol"], metadata={"help": "settling force band, N (default %(default)s)"})
    max_delay: float = field(default=DEFAULTS["max_delay"], metadata={"help": "s (default %(default)s)"})
    resolution: float = field(default=DEFAULTS["resolution"], metadata={"help": "s (default %(default)s)"})
    lag: float = field(default=DEFAULTS["lag"], metadata={"help": "neuromuscular lag, s (default %(default)s)"})
    confirm: tuple[str, ...] = field(
        default=(),
        metadata={
            "type": typed("--confirm", _parse_labels, "comma-separated cell labels"),
            "metavar": "CONFIRM",
            "help": "comma-separated cells to rerun on pymunk at both ends",
        },
    )
    out: str = field(default=DEFAULT_OUT, metadata={"option": OUT})
    backend: str = field(default="local", metadata={"option": BACKEND})
    workers: int | None = field(default=None, metadata={"option": WORKERS})
    address: str | None = field(default=None, metadata={"option": ADDRESS})
    no_figures: bool = field(default=False, metadata={"option": NO_FIGURES})
    no_progress: bool = field(default=False, metadata={"option": NO_PROGRESS})

    def kwargs(self) -> dict:
        """The keyword arguments of :func:`~baselines.experiments.delay_margin.study` this record
        stands for (``figures`` and ``progress`` for the fields ``no_figures`` and
        ``no_progress``; every other field by its name)."""
        own = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        renamed = {"figures": not own.pop("no_figures"), "progress": not own.pop("no_progress")}
        return {**own, **renamed}


def config_from_args(args: argparse.Namespace) -> DelayMarginConfig:
    """The :class:`DelayMarginConfig` of parsed ``consensus-env delay-margin`` arguments."""
    return record_from_args(DelayMarginConfig, args)
