"""The settings of one ``consensus-env attack`` run: :class:`AttackConfig`, one typed record whose
fields are the command's options (:func:`consensus_env.options.add_fields` builds them, in field
order, from each field's default and ``metadata``: the shared option it is, its help, its argparse
type; the sweep's own in an argument group of their own), and :meth:`AttackConfig.kwargs`, the
keyword arguments of :func:`~baselines.experiments.attack_search.attack` (one cell) or of
:func:`baselines.experiments.attack.attack_sweep` (``sweep``) it stands for; with the checks of
the sweep's own arguments (alphas, KIs, arms sets) that the record's types apply.  Re-exported by
:mod:`baselines.experiments.attack`.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
from collections.abc import Mapping
from dataclasses import dataclass, field

from consensus_env import backends
from consensus_env.cell import ALPHAS, DYNAMIC, KINEMATIC, KIS, Cell, sweep_cells
from consensus_env.options import (
    ADDRESS,
    ALPHA,
    BACKEND,
    CONTROLLER,
    KI,
    NO_PROGRESS,
    OUT,
    SEED,
    WORKERS,
    CollectSet,
    StoreTuple,
    add_fields,
    arg_float_list,
    arg_int,
    record_from_args,
    typed,
)
from consensus_env.scenarios import CONFIGURATIONS, PAPER_NOISE

from ..arguments import DURATION, EPISODES, NETWORK
from .attack_search import SIGNALS, attack, check_arms, check_generations, load_config

__all__ = [
    "AttackConfig",
    "config_from_args",
    "add_config_arguments",
    "check_alphas",
    "check_KIs",
    "check_arms_sets",
    "ONE_CELL",
    "SWEEP_ONLY",
]


# --- the sweep's own arguments ---------------------------------------------------------------------------
def _check_values(name: str, values, check) -> tuple[float, ...]:
    if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
        raise ValueError(f"{name} must be a sequence of numbers, got {values!r}")
    values = tuple(values)
    for v in values:
        try:
            check(v)
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
    if len(set(values)) != len(values):
        raise ValueError(f"{name} must be distinct, got {list(values)!r}")
    return tuple(float(v) for v in values)


def check_alphas(alphas) -> tuple[float, ...]:
    """``alphas`` (the dynamic controller's cells) as floats if each is a valid alpha, once."""
    return _check_values("alphas", alphas, lambda a: Cell(DYNAMIC, a))


def check_KIs(KIs) -> tuple[float, ...]:
    """``KIs`` (the kinematic controller's cells at alpha = 0) as floats if each is a valid KI, once."""
    return _check_values("KIs", KIs, lambda k: Cell(KINEMATIC, 0.0, k))


def check_arms_sets(arms_sets) -> list[tuple[int, ...]]:
    """``arms_sets`` as tuples of arm indices: each a valid ``arms`` (:func:`attack`), distinct, at least one."""
    if isinstance(arms_sets, (str, bytes)) or not hasattr(arms_sets, "__iter__"):
        raise ValueError(
            f"arms_sets must be a sequence of arm-index sequences such as [(0,), (0, 1)], got {arms_sets!r}"
        )
    sets = []
    for arms in arms_sets:
        try:
            sets.append(check_arms(arms))
        except ValueError as exc:
            raise ValueError(f"arms_sets: {exc}") from None
    if not sets or len(set(sets)) != len(sets):
        raise ValueError(f"arms_sets must be distinct sets of arms, at least one, got {[list(a) for a in sets]!r}")
    return sets


def _parse_arms(text: str) -> tuple[int, ...]:
    """``"0,3"`` -> (0, 3) (a blank text: no arm)."""
    return tuple(int(a) for a in text.split(",")) if text.strip() else ()


#: :func:`attack`'s defaults (the single attack's cell and arms when the record leaves them None).
_ATTACK = {name: p.default for name, p in inspect.signature(attack).parameters.items()}
#: The fields of the single attack's cell and arms, and their options (none of them with ``sweep``).
ONE_CELL = {"alpha": "--alpha", "controller": "--controller", "KI": "--KI", "arms": "--arms"}
#: The fields of the sweep only, and their options (the argument group "the attack over the sweep").
SWEEP_ONLY = {
    "alphas": "--alphas",
    "KIs": "--KIs",
    "arms_sets": "--arms-sets",
    "backend": "--backend",
    "workers": "--workers",
    "address": "--address",
}


@dataclass(frozen=True, kw_only=True)
class AttackConfig:
    """The options of one ``consensus-env attack`` run, one field each (its ``metadata`` is its
    help); ``out`` is required.  None in the single attack's ``alpha``, ``controller`` and
    ``arms``: :func:`attack`'s default; None in the sweep's ``alphas``, ``KIs``, ``arms_sets`` and
    ``backend``: :func:`~baselines.experiments.attack.attack_sweep`'s (a field of one mode set in
    the other is refused by :meth:`kwargs`).  ``set``: Scenario field changes over ``config``'s
    fields.  The values are checked where they are used (the attack, the sweep, the env), as a
    Python call checks them; the command line's types check the syntax and apply the same
    owners' rules first.  The fields are named after the options; :meth:`kwargs` names them as
    the attack does."""

    config: str = field(
        default="robust",
        metadata={
            "help": "a named configuration (%(configs)s) or a JSON file of Scenario fields",
            "lists": {"configs": CONFIGURATIONS},
        },
    )
    alpha: float | None = field(
        default=None,
        metadata={"option": ALPHA, "help": ALPHA.kwargs["help"] + f" (default {_ATTACK['alpha']:g}; one cell)"},
    )
    controller: str | None = field(
        default=None,
        metadata={"option": CONTROLLER, "help": f"embedded controller (default {_ATTACK['controller']}; one cell)"},
    )
    KI: float | None = field(default=None, metadata={"option": KI})
    network: str = field(default="paper", metadata={"option": NETWORK})
    arms: tuple[int, ...] | None = field(
        default=None,
        metadata={
            "metavar": "ARMS",
            "type": typed("--arms", _parse_arms, "comma-separated arm indices"),
            "help": "attacked arms, comma-separated 0-based indices (e.g. 0,3; default 0; one cell)",
        },
    )
    signal: str = field(
        default="both",
        metadata={"choices": SIGNALS, "help": "the attack signal's form (default %(default)s)"},
    )
    segments: int = field(default=15, metadata={"help": "piecewise-constant segments per episode"})
    generations: int = field(
        default=30,
        metadata={
            "type": arg_int("--generations", check_generations),
            "help": "CMA-ES generations (default %(default)s)",
        },
    )
    popsize: int = field(default=12, metadata={"help": "CMA-ES candidates per generation (default %(default)s)"})
    episodes: int = field(default=2, metadata={"option": EPISODES, "help": "episodes (seeds) per candidate"})
    seed: int = field(default=0, metadata={"option": SEED})
    sigma0: float = field(default=0.5, metadata={"help": "CMA-ES initial step size"})
    engage_time: float = field(
        default=10.0, metadata={"help": "the warm-up before the operators engage, s (default %(default)s)"}
    )
    duration: float = field(default=30.0, metadata={"option": DURATION})
    no_noise: bool = field(
        default=False, metadata={"action": "store_true", "help": "no measurement noise (default: the paper's)"}
    )
    set: Mapping | None = field(
        default=None,
        metadata={"metavar": "NAME=VALUE", "action": CollectSet, "help": "a Scenario field change (repeatable)"},
    )
    out: str = field(
        metadata={
            "option": OUT,
            "help": "output directory (state, report, the worst signal's recording; with --sweep one sub-directory "
            "per cell and the summary)",
        }
    )
    no_confirm: bool = field(
        default=False, metadata={"action": "store_true", "help": "skip the pymunk confirmation and recording"}
    )
    sweep: bool = field(
        default=False,
        metadata={
            "action": "store_true",
            "help": "attack every cell of the sweep (the dynamic controller at each of --alphas, the kinematic one "
            "at alpha = 0 at each of --KIs) for each of --arms-sets, each cell in OUT/<cell>, with OUT/summary.json "
            "and .md; a second run reuses finished cells and resumes the others",
        },
    )
    alphas: tuple[float, ...] | None = field(
        default=None,
        metadata={
            "type": arg_float_list("--alphas", check_alphas),
            "metavar": "A,A,...",
            "help": f"the sweep's alphas (default {','.join(f'{a:g}' for a in ALPHAS)})",
        },
    )
    KIs: tuple[float, ...] | None = field(
        default=None,
        metadata={
            "type": arg_float_list("--KIs", check_KIs),
            "metavar": "K,K,...",
            "help": f"the sweep's kinematic KIs (default {','.join(f'{k:g}' for k in KIS)}; '' for none)",
        },
    )
    arms_sets: tuple[tuple[int, ...], ...] | None = field(
        default=None,
        metadata={
            "action": StoreTuple,
            "type": typed("--arms-sets", _parse_arms, "comma-separated arm indices", check_arms),
            "metavar": "ARMS",
            "help": "the sets of attacked arms, each comma-separated (e.g. 0 0,1,2,3,4,5; default 0)",
        },
    )
    backend: str | None = field(default=None, metadata={"option": BACKEND})
    workers: int | None = field(default=None, metadata={"option": WORKERS})
    address: str | None = field(default=None, metadata={"option": ADDRESS})
    no_progress: bool = field(
        default=False,
        metadata={
            "option": NO_PROGRESS,
            "help": "hide the progress (the sweep's bar, the single attack's generations)",
        },
    )

    def _common(self) -> dict:
        """The keywords of :func:`attack` that the record sets for one cell and for the sweep
        (``config`` with ``set``'s changes over its fields, ``noise`` from ``no_noise``, ``confirm``
        from ``no_confirm``)."""
        fields = {**load_config(self.config), **(self.set or {})}
        return dict(
            config=fields if self.set else self.config,
            network=self.network,
            signal=self.signal,
            segments=self.segments,
            generations=self.generations,
            popsize=self.popsize,
            episodes=self.episodes,
            seed=self.seed,
            sigma0=self.sigma0,
            engage_time=self.engage_time,
            duration=self.duration,
            noise=None if self.no_noise else PAPER_NOISE,
            confirm=not self.no_confirm,
        )

    def kwargs(self) -> dict:
        """The keyword arguments this record stands for: :func:`attack`'s (one cell; ``out_dir``
        and ``progress`` for ``out`` and ``no_progress``, the others by name, a None cell or arms
        :func:`attack`'s default), or with ``sweep`` those of
        :func:`~baselines.experiments.attack.attack_sweep` (its ``alphas``, ``KIs``, ``arms_sets``
        and ``backend`` for None, and :func:`attack`'s other keywords).  A field of the other mode
        that is set, or a sweep of no cell, is a ValueError naming its options."""
        if not self.sweep:
            given = [flag for name, flag in SWEEP_ONLY.items() if getattr(self, name) is not None]
            if given:
                raise ValueError(f"{', '.join(given)}: only with --sweep (the attack over the sweep)")
            cell = {name: _ATTACK[name] if getattr(self, name) is None else getattr(self, name) for name in ONE_CELL}
            return {**cell, "out_dir": self.out, "progress": not self.no_progress, **self._common()}
        given = [flag for name, flag in ONE_CELL.items() if getattr(self, name) is not None]
        if given:
            raise ValueError(
                f"{', '.join(given)} set(s) one cell's attack; with --sweep the cells come from --alphas, --KIs "
                "and --arms-sets"
            )
        try:
            arms_sets = tuple(check_arms_sets(self.arms_sets or ((0,),)))
        except ValueError as exc:
            raise ValueError(f"--arms-sets: {exc}") from None
        cells = dict(alphas=ALPHAS if self.alphas is None else self.alphas, KIs=KIS if self.KIs is None else self.KIs)
        if not sweep_cells(**cells):
            raise ValueError("--alphas and --KIs give no cell of the sweep")
        backend = self.backend or "local"
        try:
            backends.check_options(backend, self.workers, self.address)
        except ValueError as exc:
            raise ValueError(f"--backend, --workers, --address: {exc}") from None
        return dict(
            out_dir=self.out,
            **cells,
            arms_sets=arms_sets,
            backend=backend,
            workers=self.workers,
            address=self.address,
            progress=not self.no_progress,
            **self._common(),
        )


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """The fields of :class:`AttackConfig` as ``parser``'s options, the sweep's own
    (:data:`SWEEP_ONLY`, ``sweep`` and ``no_progress``) in the group "the attack over the sweep"."""
    names = [f.name for f in dataclasses.fields(AttackConfig)]
    first = names.index("sweep")
    add_fields(parser, AttackConfig, names[:first])
    add_fields(parser.add_argument_group("the attack over the sweep"), AttackConfig, names[first:])


def config_from_args(args: argparse.Namespace) -> AttackConfig:
    """The :class:`AttackConfig` of parsed ``consensus-env attack`` arguments."""
    return record_from_args(AttackConfig, args)
