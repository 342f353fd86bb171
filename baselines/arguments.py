"""Argument checks shared by the baselines' functions, the argparse types of their commands, and
the options several of those commands share (each declared once, as a
:class:`consensus_env.options.Option`; the options the library's applications share too, such as
``--out``, ``--seed`` and ``--plant``, are declared in :mod:`consensus_env.options`).

Each ``check_*`` function is the one place a rule is written; it returns the normalised value or
raises ValueError naming the parameter and the value.  The ``arg_*`` factories make argparse
types that parse the syntax of a command-line value and then, when given one, apply the owning
function's check, so that a command line and a Python call reject the same values with the same
words and no range is written twice.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from consensus_env.envs.core import PAPER_TARGET as _PAPER_TARGET
from consensus_env.network import PRESETS as NETWORK_PRESETS
from consensus_env.options import (
    DURATION,
    Option,
    arg_float,
    arg_float_list,
    arg_float_pair,
    arg_int,
    arg_int_list,
    option,
    parse_pair,
    typed,
)

__all__ = [
    "PAPER_TARGET",
    "is_int",
    "is_real",
    "check_int",
    "check_number",
    "check_target",
    "check_scenario_field",
    "check_env_option",
    "jsonable",
    "arg_int",
    "arg_float",
    "arg_target",
    "arg_int_list",
    "arg_float_list",
    "arg_float_pair",
    "Option",
    "TIMESTEPS",
    "EVAL_SEED",
    "SHIP",
    "SUBSTEPS",
    "W_TRACK",
    "W_EFFORT",
    "MODEL",
    "EPISODES",
    "NETWORK",
    "DURATION",
]

#: The paper's operator target x_h (Sec. V-B), m: the env's, defined once there.
PAPER_TARGET = _PAPER_TARGET


# --- value checks ---------------------------------------------------------------------------------
def is_int(v) -> bool:
    """An integer (Python or numpy), not a bool."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def is_real(v) -> bool:
    """A real number (Python or numpy), not a bool."""
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def check_int(name: str, value, minimum: int) -> int:
    """``value`` as an int if it is an integer >= ``minimum``."""
    if not is_int(value) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_number(
    name: str, value, *, minimum: float | None = None, positive: bool = False, maximum: float | None = None
) -> float:
    """``value`` as a float if it is a finite number, >= ``minimum``, > 0 if ``positive`` and
    <= ``maximum`` (each when given)."""
    if not is_real(value) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be a finite number >= {minimum:g}, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be <= {maximum:g}, got {value!r}")
    return float(value)


def check_target(target, *, allow_mapping: bool = False):
    """``"random"``, ``"paper"`` (:data:`PAPER_TARGET`) or an (x, y) pair in metres; with
    ``allow_mapping`` also a mapping agent -> target (the env checks its agents and pairs)."""
    if isinstance(target, str):
        if target == "paper":
            return PAPER_TARGET
        if target == "random":
            return "random"
        raise ValueError(f"target must be 'random', 'paper' or an (x, y) pair in metres, got {target!r}")
    if isinstance(target, Mapping):
        if allow_mapping:
            return {a: check_target(t) for a, t in target.items()}
        raise ValueError("target must be 'random', 'paper' or one (x, y) pair (one operator), got a mapping")
    try:
        pair = tuple(float(v) for v in target)
    except (TypeError, ValueError):
        raise ValueError(f"target must be 'random', 'paper' or an (x, y) pair in metres, got {target!r}") from None
    if len(pair) != 2 or not all(math.isfinite(v) for v in pair):
        raise ValueError(f"target must be a finite (x, y) pair in metres, got {target!r}")
    return pair


def check_scenario_field(name: str, value):
    """``value`` as the :class:`~consensus_env.scenarios.Scenario` field ``name`` holds it, checked
    by the Scenario itself (:func:`consensus_env.scenarios.check_field`)."""
    from consensus_env.scenarios import check_field

    return check_field(name, value)


def check_env_option(name: str, value):
    """``value`` as the operator env's option ``name`` holds it, checked by the env's own
    validation (:func:`consensus_env.envs.core.make_config`, every other option at its default)."""
    from consensus_env.envs.core import make_config

    return getattr(make_config(**{name: value}), name)


def jsonable(v):
    """``v`` with numpy scalars and arrays as Python values, tuples as lists, non-finite floats
    as None (JSON without NaN)."""
    if v is None or isinstance(v, (bool, str)):
        return v
    if is_int(v):
        return int(v)
    if is_real(v):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, Mapping):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [jsonable(x) for x in v]
    return repr(v)


# --- argparse types (the syntax ones are consensus_env.options') ---------------------------------
def arg_target(flag: str = "--target", words=("random", "paper")):
    """argparse type: one of ``words`` or ``X,Y`` in metres; then :func:`check_target`."""

    def parse(text: str):
        return text if text in words else parse_pair(text)

    return typed(
        flag,
        parse,
        f"{' or '.join(repr(w) for w in words)} or X,Y in metres",
        lambda v: v if isinstance(v, str) else check_target(v),
    )


# --- options of the baselines' commands ------------------------------------------------------------
#: Agent steps a training run takes (all env slots).
TIMESTEPS = option("--timesteps", type=int, help="agent steps to train for (all env slots)")
#: The first held-out evaluation seed (never a training seed).
EVAL_SEED = option("--eval-seed", type=int, help="seed of the first held-out evaluation episode")
#: Copy the trained model into the package's shipped models.
SHIP = option("--ship", action="store_true", help="copy the model to baselines/models/ (must be < 2 MB)")
SUBSTEPS = option("--substeps", type=int, default=None, help="plant steps per 5 ms control period")
W_TRACK = option("--w-track", type=float, default=None, help="reward weight of tracking (default: the env's)")
W_EFFORT = option("--w-effort", type=float, default=None, help="reward weight of effort (default: the env's)")
#: A trained model's file (SB3 zips are pickles: only files you trust).
MODEL = option(
    "--model",
    metavar="PATH",
    default=None,
    help="a model file you trust (default: the shipped one; SB3 zips are pickles)",
)
EPISODES = option("--episodes", type=int, help="episodes (default: %(default)s)")
#: The network preset a command runs on (:data:`consensus_env.network.PRESETS`).
NETWORK = option(
    "--network",
    choices=NETWORK_PRESETS,
    default="paper",
    help="the network preset (consensus_env.network.PRESETS: %(choices)s; paper: constant 0.5 s delays); one "
    "network per run",
)
