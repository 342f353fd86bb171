"""Command-line options that several ``consensus-env`` subcommands share, each declared once.

An :class:`Option` holds what an option means wherever it appears: its flag, how its value is
read (type, action, choices, metavar) and the help that says what it is.  A subcommand adds it
with :meth:`Option.add`, giving what is its own: the default, and a help of its own where the
shared one does not say enough (``%(default)s`` in a help is argparse's)::

    OUT.add(parser, default="paper_out")
    SEED.add(parser, default=0, help="seed of the first episode")

The options of the library's applications live here; the baselines' commands add theirs in
:mod:`baselines.arguments` with the same class.

A command whose options are the fields of a config dataclass builds them with
:func:`add_fields`: the flag, type and default come from the field, the help (and choices,
metavar, an argparse type or action) from its ``metadata``, so that a field is declared once,
with its documentation; a field may also be one of the shared options (``metadata["option"]``).

A help that names a registry's names reads them when it is printed: argparse's
``%(choices)s``, or ``%(KEY)s`` for a live list attached with :func:`listing` (an
:class:`Option`'s ``lists``, a field's ``metadata["lists"]``).  Choices given as a registry's
live view (:class:`consensus_env._registry.Names`, or the registry's dict) accept a name
registered after the parser was built.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import types
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from .backends import BACKENDS, MAX_WORKERS, check_workers
from .scenarios import CONFIGURATIONS, CONTROLLERS, PLANTS

__all__ = [
    "Option",
    "Listed",
    "listing",
    "CONFIG",
    "SET",
    "record_from_args",
    "OUT",
    "SEED",
    "PLANT",
    "BACKEND",
    "WORKERS",
    "ADDRESS",
    "NO_PROGRESS",
    "NO_FIGURES",
    "QUICK",
    "JSON",
    "ALPHA",
    "CONTROLLER",
    "KI",
    "TARGET",
    "RECORD",
    "CERTIFICATES",
    "DURATION",
    "typed",
    "parse_pair",
    "parse_set",
    "arg_int",
    "arg_float",
    "arg_float_pair",
    "arg_int_list",
    "arg_float_list",
    "StoreTuple",
    "AppendTuple",
    "CollectSet",
    "add_fields",
]

#: The argparse keywords an Option may fix (``dest`` follows from the flag).
_KEYWORDS = frozenset({"type", "action", "choices", "metavar", "help", "default", "required"})
#: The keywords :func:`add_fields` reads from a field's ``metadata``.
_FIELD_KEYWORDS = ("help", "choices", "metavar", "type", "action")


class Listed:
    """A live list in a help text: prints as the names ``source`` holds when the help is printed,
    joined by ", " (``source`` an iterable of names, such as a registry or its
    :class:`~consensus_env._registry.Names`, or a callable returning one).  A name registered
    after the parser was built is in it."""

    def __init__(self, source):
        self._source = source

    def names(self) -> tuple[str, ...]:
        return tuple(self._source() if callable(self._source) else self._source)

    def __str__(self) -> str:
        return ", ".join(self.names())


def listing(action: argparse.Action, **lists) -> argparse.Action:
    """``action`` with ``%(KEY)s`` in its help printing the live list ``lists[KEY]`` (a
    :class:`Listed` source; argparse's own ``%(choices)s`` does this for the choices)."""
    for key, source in lists.items():
        if hasattr(action, key):
            raise ValueError(f"lists: {key!r} is already an attribute of the {action.option_strings} action")
        setattr(action, key, Listed(source))
    return action


@dataclass(frozen=True)
class Option:
    """One command-line option: ``flag`` and the :meth:`argparse.ArgumentParser.add_argument`
    keywords every command shares (``kwargs``); ``lists`` are the live lists its help names
    (``%(KEY)s``, see :func:`listing`)."""

    flag: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    lists: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if not self.flag.startswith("--"):
            raise ValueError(f"flag must start with '--', got {self.flag!r}")
        unknown = set(self.kwargs) - _KEYWORDS
        if unknown:
            raise ValueError(f"kwargs: unknown add_argument keywords {sorted(unknown)} for {self.flag}")

    def add(self, parser: argparse.ArgumentParser | argparse._ArgumentGroup, **own) -> argparse.Action:
        """Add this option to ``parser`` (a parser or an argument group), with the command's
        ``own`` keywords (default, help, ...) over the shared ones."""
        unknown = set(own) - _KEYWORDS
        if unknown:
            raise ValueError(f"unknown add_argument keywords {sorted(unknown)} for {self.flag}")
        return listing(parser.add_argument(self.flag, **{**self.kwargs, **own}), **self.lists)


def option(flag: str, *, lists: dict | None = None, **kwargs) -> Option:
    """``Option(flag, kwargs, lists)``."""
    return Option(flag, kwargs, dict(lists or {}))


# --- argparse types ---------------------------------------------------------------------------------
def typed(flag: str, parse: Callable[[str], object], what: str, check: Callable | None = None):
    """argparse type of ``flag``: ``parse(text)`` (a ValueError: "``flag`` must be ``what``"), then
    ``check(value)`` if given (its ValueError's words, after the flag).  The owner's ``check`` is
    the one rule, so a command line and a Python call reject a value with the same words."""

    def convert(text: str):
        try:
            value = parse(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be {what}, got {text!r}") from None
        if check is not None:
            try:
                value = check(value)
            except ValueError as exc:
                raise argparse.ArgumentTypeError(f"{flag}: {exc}") from None
        return value

    convert.__name__ = flag  # argparse names the type in its messages
    return convert


def arg_int(flag: str, check: Callable[[int], object] | None = None):
    """argparse type: an integer, then ``check(value)`` (the owner's rule) if given."""
    return typed(flag, int, "an integer", check)


def arg_float(flag: str, check: Callable[[float], object] | None = None):
    """argparse type: a number, then ``check(value)`` (the owner's rule) if given."""
    return typed(flag, float, "a number", check)


def parse_pair(text: str) -> tuple[float, float]:
    """``X,Y`` as two floats (ValueError otherwise)."""
    parts = text.split(",")
    if len(parts) != 2:
        raise ValueError(text)
    return float(parts[0]), float(parts[1])


def parse_set(items) -> dict:
    """``["NAME=VALUE", ...]`` -> {NAME: VALUE} with VALUE a Python literal (a bare word is a string)."""
    out = {}
    for item in items or ():
        name, sep, value = str(item).partition("=")
        name = name.strip()
        if not sep or not name.isidentifier():
            raise ValueError(f"--set must be NAME=VALUE with a Python identifier NAME, got {item!r}")
        if name in out:
            raise ValueError(f"--set {name} given twice")
        try:
            out[name] = ast.literal_eval(value.strip())
        except (ValueError, SyntaxError):
            if not value.strip().isidentifier():
                raise ValueError(f"--set {name}: {value!r} is not a Python literal") from None
            out[name] = value.strip()
    return out


def parse_weights(text: str) -> dict[str, float]:
    """``"TERM=WEIGHT,TERM=WEIGHT"`` -> {TERM: WEIGHT} (numbers; a term named twice is an error)."""
    out: dict[str, float] = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(item)
        if name in out:
            raise ValueError(name)
        out[name] = float(value)
    return out


def _check_weights(weights: dict) -> dict:
    """The reward registry's rule (:func:`consensus_env.rewards.check_weights`), imported when used."""
    from .rewards import check_weights

    check_weights(weights)
    return weights


def _reward_terms():
    """The registered reward terms' names (:data:`consensus_env.rewards.REWARD_TERMS`), imported when used."""
    from .rewards import REWARD_TERMS

    return REWARD_TERMS


def arg_float_pair(flag: str, check: Callable | None = None):
    """argparse type: ``X,Y`` (two numbers), then ``check(pair)`` if given."""
    return typed(flag, parse_pair, "X,Y (two numbers)", check)


def arg_int_list(flag: str, check=None):
    """argparse type: comma-separated integers, then ``check(values)`` if given."""
    return typed(flag, lambda text: [int(v) for v in text.split(",")], "comma-separated integers", check)


def arg_float_list(flag: str, check=None):
    """argparse type: comma-separated numbers (an empty or blank text is the empty list), then
    ``check(values)`` if given."""
    return typed(
        flag,
        lambda text: [float(v) for v in text.split(",")] if text.strip() else [],
        "comma-separated numbers",
        check,
    )


# --- argparse actions whose values are a record's (tuples and mappings, not lists) ---------------------
class StoreTuple(argparse.Action):
    """``nargs="+"`` (unless told otherwise), the values as a tuple."""

    def __init__(self, option_strings, dest, nargs="+", **kwargs):
        super().__init__(option_strings, dest, nargs=nargs, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, tuple(values))


class AppendTuple(argparse.Action):
    """A repeatable option: the tuple of its values, in the order given (the default when it is
    not given)."""

    def __call__(self, parser, namespace, values, option_string=None):
        earlier = getattr(namespace, self.dest, None)
        setattr(namespace, self.dest, (*(earlier if earlier is not self.default else ()), values))


class CollectSet(argparse.Action):
    """A repeatable ``--set NAME=VALUE``: the mapping {NAME: VALUE} of every one given
    (:func:`parse_set`'s rules; a NAME given twice is an error)."""

    def __call__(self, parser, namespace, values, option_string=None):
        earlier = getattr(namespace, self.dest, None)
        earlier = {} if earlier is None or earlier is self.default else dict(earlier)
        try:
            ((name, value),) = parse_set([values]).items()
            if name in earlier:
                raise ValueError(f"--set {name} given twice")
        except ValueError as exc:
            raise argparse.ArgumentError(self, str(exc)) from None
        setattr(namespace, self.dest, {**earlier, name: value})


# --- the shared options -------------------------------------------------------------------------------
#: A named configuration (:data:`consensus_env.scenarios.CONFIGURATIONS`) or a JSON file of
#: Scenario fields (:func:`consensus_env.scenarios.configuration` reads it).
CONFIG = option(
    "--config",
    metavar="NAME|FILE",
    default="paper",
    help="a named configuration (%(configs)s; default %(default)s) or a JSON file of Scenario fields",
    lists={"configs": CONFIGURATIONS},
)
#: Scenario field changes over ``--config`` (a mapping; :class:`CollectSet`).
SET = option(
    "--set",
    metavar="NAME=VALUE",
    action=CollectSet,
    default=None,
    help="a Scenario field change over --config, VALUE a Python literal (repeatable)",
)
#: Where a command writes its results (a directory, or with ``metavar="FILE.json"`` one file).
OUT = option("--out", metavar="DIR", default=None, help="output directory (default: %(default)s)")
#: The seed of a command's first episode (or run); the ones after it follow from it.
SEED = option("--seed", type=int, help="seed of the first episode (default: %(default)s)")
#: The arms' plant (:data:`consensus_env.scenarios.PLANTS`).
PLANT = option("--plant", choices=PLANTS, default=None, help="the arms' plant (default: the env's, pymunk)")
#: Where a sweep's tasks run (:data:`consensus_env.backends.BACKENDS`).
BACKEND = option(
    "--backend",
    choices=BACKENDS,
    default="local",
    help="local: a process pool on this machine (default); ray: Ray tasks",
)
#: The local backend's worker processes.
WORKERS = option(
    "--workers",
    type=arg_int("--workers", check_workers),
    default=None,
    help=f"local worker processes (default: min({MAX_WORKERS}, CPU count))",
)
#: The Ray cluster of the ray backend.
ADDRESS = option(
    "--address",
    metavar="ADDR",
    default=None,
    help="Ray cluster address (with --backend ray; default: start a local Ray instance)",
)
NO_PROGRESS = option("--no-progress", action="store_true", help="hide the progress bar")
NO_FIGURES = option("--no-figures", action="store_true", help="skip the PNGs (no matplotlib needed)")
#: A short run: a smoke test, not the documented numbers (each command says what it shortens).
QUICK = option("--quick", action="store_true", help="short runs (a smoke test, not the documented numbers)")
JSON = option("--json", action="store_true", help="print one JSON object instead of a summary")
#: The controller's integral gain alpha of eq. (6); 1/alpha is the manipulability index.
ALPHA = option(
    "--alpha", type=float, help="the controller's integral gain alpha of eq. (6); 1/alpha is the manipulability index"
)
#: The embedded controller (:data:`consensus_env.scenarios.CONTROLLERS`).
CONTROLLER = option("--controller", choices=CONTROLLERS, default="dynamic", help="embedded controller")
#: The kinematic controller's PI servo integral gain.
KI = option("--KI", type=float, default=None, help="PI servo integral gain (kinematic controller only)")
#: The operators' target: 'paper', 'random' or a point.
TARGET = option("--target", default="paper", help="'paper' (x_h = (2.6, 0.9), default), 'random' or X,Y in metres")
#: How long a run or an episode lasts (for an operator episode: after the warm-up), s.
DURATION = option("--duration", type=float, default=None, help="episode length after the warm-up, s")
#: Also measure the gain certificates (:mod:`consensus_env.certificates`) of every episode.
CERTIFICATES = option(
    "--certificates",
    action="store_true",
    help="also report each episode's gain-certificate ratio measured/bound (worst over the bounds whose "
    "assumptions the run meets: Theorem 1's, Remark 5's for joint_pd; re-runs the episodes)",
)
#: Record the episodes into a directory (replayable with ``consensus-env replay``).
RECORD = option("--record", metavar="DIR", default=None, help="record every episode in DIR")
#: The reward terms' weights (:mod:`consensus_env.rewards`), the env's ``weights`` option.
WEIGHTS = option(
    "--weights",
    type=typed("--weights", parse_weights, "TERM=WEIGHT,... (for example effort=4e-3,track=1)", _check_weights),
    default=None,
    metavar="TERM=W,...",
    help="reward-term weights (consensus_env.rewards.REWARD_TERMS: %(terms)s; a term not named keeps its "
    "default), for example effort=4e-3",
    lists={"terms": _reward_terms},
)


# --- options from a config record ---------------------------------------------------------------------
def _field_type(flag: str, hint) -> dict[str, Any]:
    """The argparse keywords that read a value of type ``hint`` (int, float, str, bool, an
    optional one of those, or ``tuple[int, ...]``)."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and len(args) == 1:
        hint = args[0]  # X | None: an X, or the default None
    if hint is bool:
        return {"action": argparse.BooleanOptionalAction}
    if hint is int:
        return {"type": arg_int(flag)}
    if hint is float:
        return {"type": arg_float(flag)}
    if hint is str:
        return {}
    if typing.get_origin(hint) is tuple and typing.get_args(hint) == (int, Ellipsis):
        return {"type": typed(flag, lambda text: tuple(int(v) for v in text.split(",")), "comma-separated integers")}
    raise TypeError(f"no command-line type for {flag} of type {hint!r}")


def record_from_args(cls, args: argparse.Namespace):
    """The record ``cls`` (a dataclass whose fields :func:`add_fields` made options) of parsed
    arguments: each field from the attribute of its name."""
    return cls(**{f.name: getattr(args, f.name) for f in dataclasses.fields(cls)})


def add_fields(parser, cls, names: Iterable[str] | None = None) -> None:
    """Add one option per field of the dataclass ``cls`` in ``names`` (default: every field, in
    field order): ``--name-with-dashes``, defaulting to the field's default (a field without one
    is a required option), with the field's ``metadata`` keywords ``help``, ``choices``,
    ``metavar``, ``type`` and ``action``.  Its value is read as the field's type
    (:func:`_field_type`) unless ``metadata`` gives a ``type`` or an ``action``.  A field whose
    ``metadata["option"]`` is a shared :class:`Option` is that option (``Option.add``, the
    field's keywords over the option's); ``metadata["lists"]`` are the live lists its help names
    (:func:`listing`).  Other metadata is not argparse's and is left alone.  An unknown name, a
    field with a default factory, or an option whose flag is not the field's, is a ValueError
    naming it."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    names = tuple(fields) if names is None else tuple(names)
    hints = typing.get_type_hints(cls)
    unknown = [n for n in names if n not in fields]
    if unknown:
        raise ValueError(f"names: {unknown} are not fields of {cls.__name__}")
    for name in names:
        f = fields[name]
        if f.default_factory is not dataclasses.MISSING:
            raise ValueError(f"names: field {name!r} of {cls.__name__} has no plain default")
        flag = "--" + name.replace("_", "-")
        own = {k: v for k, v in f.metadata.items() if k in _FIELD_KEYWORDS}
        own.update({"required": True} if f.default is dataclasses.MISSING else {"default": f.default})
        shared = f.metadata.get("option")
        if shared is not None:
            if not isinstance(shared, Option) or shared.flag != flag:
                raise ValueError(f"field {name!r} of {cls.__name__}: option must be the Option {flag}, got {shared!r}")
            action = shared.add(parser, **own)
        else:
            read = {} if "type" in own or "action" in own else _field_type(flag, hints[name])
            action = parser.add_argument(flag, **read, **own)
        listing(action, **f.metadata.get("lists", {}))
