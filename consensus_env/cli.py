"""The ``consensus-env`` command: reproduce | benchmark | train | evaluate | speed | optimal | ...

Each subcommand lives in its own module, imported only when that subcommand is run or its
``--help`` is asked for: ``consensus-env --help`` imports none of them (nor numba, pymunk, torch,
stable-baselines3, Gymnasium or NumPy), and ``reproduce`` does not need the training extras.  A
subcommand module provides ``add_arguments(parser)`` and ``run(args) -> int``.

Plugins (:mod:`consensus_env.plugins`): the installed entry points of ``consensus_env.plugins``
are loaded when a subcommand is chosen, before its module is imported; ``--plugin MODULE`` or
``--plugin FILE.py`` (repeatable, before or after the subcommand: each is moved ahead of it)
loads one more as it is parsed.  A plugin that fails is a usage error naming it (exit status 2).
"""

from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> (module, help). Each module provides add_arguments(parser) and run(args) -> int.
SUBCOMMANDS = {
    "reproduce": ("consensus_env.apps.reproduce", "run the paper's Sec. V simulations, write figures and a table"),
    "speed": ("consensus_env.apps.speed", "benchmark every layer against the bare pymunk world"),
    "evaluate": ("baselines.experiments.evaluate", "evaluate an operator policy on the Gymnasium env"),
    "benchmark": (
        "baselines.experiments.benchmark",
        "sweep alpha and KI for several operators (the manipulability benchmark)",
    ),
    "train": ("baselines.training.cli", "train an operator (CMA-ES, or PPO/SAC with stable-baselines3)"),
    "optimal": ("baselines.experiments.optimal", "the open-loop optimal force sequence of one deterministic episode"),
    "failures": ("baselines.experiments.failures", "count failures of PD and hostile operators, paper and robust"),
    "frontier": (
        "baselines.training.frontier",
        "train every cell's operator, accept it against PD, and trace the effort-accuracy frontier",
    ),
    "rl-report": (
        "baselines.training.report",
        "aggregate training runs with rliable: IQM, performance profiles, probability of improvement over PD",
    ),
    "tug-of-war": (
        "baselines.training.tug_of_war",
        "two operators on different arms pull through the network; settle points vs the closed-form rest point",
    ),
    "play": ("consensus_env.apps.play", "operate one arm yourself (mouse, keyboard or gamepad) in a pygame window"),
    "replay": ("consensus_env.apps.replay", "re-simulate a recorded episode; --check compares it bit for bit"),
    "networks": ("consensus_env.apps.networks", "jitter, loss and switching networks on the paper's scenario"),
    "fit-human": ("baselines.experiments.fit_human", "fit a human operator model to a recording (human:FILE)"),
    "sluggish": ("consensus_env.apps.sluggish", "Remark 5's teleoperator over K_D: effort, time, L2 gain vs bound"),
    "attack": ("baselines.experiments.attack", "CMA-ES search for operator forces that break the loop"),
    "delay-margin": ("baselines.experiments.delay_margin", "largest reaction delay of delayed_pd per alpha and KI"),
}


class _PluginAction(argparse.Action):
    """``--plugin SPEC``: load the plugin as the option is parsed (before the subcommand's parser
    reads its choices); the values given are kept in order."""

    def __call__(self, parser, namespace, values, option_string=None):
        from .plugins import PluginError, load_plugin

        try:
            load_plugin(values)
        except PluginError as exc:
            parser.error(str(exc))
        setattr(namespace, self.dest, [*(getattr(namespace, self.dest, None) or []), values])


class _SubcommandParser(argparse.ArgumentParser):
    """The parser of one subcommand: its module is imported, and its options added, the first time
    the parser parses or prints its help (when the subcommand is chosen)."""

    def __init__(self, *args, module: str, **kwargs):
        super().__init__(*args, **kwargs)
        self.set_defaults(_module=module)
        self._module_name: str | None = module

    def _load(self) -> None:
        module, self._module_name = self._module_name, None
        if module is None:
            return
        from .plugins import PluginError, load_plugins

        try:
            load_plugins()
        except PluginError as exc:
            self.error(str(exc))
        try:
            importlib.import_module(module).add_arguments(self)
        except ImportError as exc:  # an optional extra is missing: the subcommand explains itself
            self.set_defaults(_missing=str(exc))

    def parse_known_args(self, args=None, namespace=None):
        self._load()
        return super().parse_known_args(args, namespace)

    def format_usage(self) -> str:
        self._load()
        return super().format_usage()

    def format_help(self) -> str:
        self._load()
        return super().format_help()


def _plugins_first(args: list[str]) -> list[str]:
    """``args`` with every ``--plugin SPEC`` (or ``--plugin=SPEC``) before a ``--`` moved to the
    front, in order: a plugin given after the subcommand loads before the subcommand's parser
    reads its choices, as one given before it does."""
    front: list[str] = []
    rest: list[str] = []
    i = 0
    while i < len(args):
        a = args[i]
        if a == "--":
            rest += args[i:]
            break
        if a == "--plugin" and i + 1 < len(args):
            front += args[i : i + 2]
            i += 2
            continue
        (front if a.startswith("--plugin=") else rest).append(a)
        i += 1
    return front + rest


class _Parser(argparse.ArgumentParser):
    """The top-level parser: ``--plugin`` is taken wherever it is given (:func:`_plugins_first`)."""

    def parse_known_args(self, args=None, namespace=None):
        args = list(sys.argv[1:] if args is None else args)
        return super().parse_known_args(_plugins_first(args), namespace)


def build_parser() -> argparse.ArgumentParser:
    """The whole command line; a subcommand's module is imported when the subcommand is parsed."""
    parser = _Parser(prog="consensus-env", description=__doc__.splitlines()[0].replace("``", ""))
    parser.add_argument(
        "--plugin",
        action=_PluginAction,
        metavar="MODULE|FILE.py",
        help="load a plugin that registers extensions: a module on sys.path or in the current directory, or a "
        "Python file (repeatable, before or after the command; the installed plugins, entry points of "
        "consensus_env.plugins, load without it)",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_SubcommandParser)
    for name, (module, help_) in SUBCOMMANDS.items():
        sub.add_parser(name, help=help_, description=help_, module=module)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "_missing", None):
        parser.exit(
            2,
            f"consensus-env {args.command}: a dependency is missing ({args._missing}); "
            f"install the matching extra, e.g. pip install 'consensus_env[all]'\n",
        )
    return int(importlib.import_module(args._module).run(args) or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
