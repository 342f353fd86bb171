"""The command-line options several subcommands share are declared once
(:mod:`consensus_env.options`, :mod:`baselines.arguments`) and keep their meaning everywhere."""

from __future__ import annotations

import argparse
import ast
import dataclasses
from pathlib import Path

import pytest

from baselines import arguments
from consensus_env import options
from consensus_env.cli import main

REPO = Path(__file__).resolve().parents[2]
SHARED = {o.flag: o for m in (options, arguments) for o in vars(m).values() if isinstance(o, options.Option)}


def _literal_flags(path: Path) -> list[tuple[int, str]]:
    """(line, flag) of every ``add_argument("--flag", ...)`` written out in ``path``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "add_argument":
            if node.args and isinstance(node.args[0], ast.Constant) and str(node.args[0].value).startswith("--"):
                found.append((node.lineno, node.args[0].value))
    return found


def test_the_shared_options_are_the_ones_meant():
    assert {"--out", "--seed", "--plant", "--backend", "--no-progress", "--workers"} <= set(SHARED)
    declared = {id(o): o for m in (options, arguments) for o in vars(m).values() if isinstance(o, options.Option)}
    assert len(SHARED) == len(declared)  # one Option per flag (a re-export is the same object)


def test_no_command_writes_out_a_shared_option():
    paths = [*(REPO / "consensus_env").rglob("*.py"), *(REPO / "baselines").rglob("*.py")]
    bad = [
        f"{p.relative_to(REPO)}:{line}: {flag}"
        for p in paths
        if p.name != "accuracy.py"  # a script of its own (python -m consensus_env.plants.accuracy)
        for line, flag in _literal_flags(p)
        if flag in SHARED
    ]
    assert bad == []


def test_the_scan_sees_a_written_out_option(tmp_path):
    """The check above can fail."""
    f = tmp_path / "cmd.py"
    f.write_text('def add_arguments(p):\n    p.add_argument("--out", default=None)\n    OUT.add(p)\n')
    assert _literal_flags(f) == [(2, "--out")]


def test_an_option_adds_the_shared_keywords_under_the_commands_own():
    parser = argparse.ArgumentParser()
    action = options.OUT.add(parser, default="x_out")
    assert action.option_strings == ["--out"] and action.metavar == "DIR" and action.default == "x_out"
    assert parser.parse_args(["--out", "y"]).out == "y"
    assert "output directory (default: x_out)" in " ".join(parser.format_help().split())


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: options.Option("out"), "flag must start with '--'"),
        (lambda: options.option("--out", dst="o"), "dst"),
        (lambda: options.OUT.add(argparse.ArgumentParser(), nargs=2), "nargs"),
    ],
)
def test_bad_declarations_are_errors_naming_the_keyword(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize("command", ["reproduce", "failures", "frontier", "benchmark", "networks"])
def test_workers_is_checked_alike_by_every_command(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--workers", "0"])
    assert exit_.value.code == 2
    assert "--workers: workers must be None or a positive integer, got 0" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["failures", "optimal", "evaluate", "train"])
def test_controller_choices_are_the_librarys(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--alpha", "1", "--controller", "hydraulic"])
    assert exit_.value.code == 2 and "--controller" in capsys.readouterr().err


# --- options from a config record ---------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class _Record:
    count: int = dataclasses.field(default=3, metadata={"help": "how many"})
    rate: float = 0.5
    name: str | None = dataclasses.field(default=None, metadata={"metavar": "NAME"})
    mode: str = dataclasses.field(default="a", metadata={"choices": ("a", "b")})
    flag: bool = True
    widths: tuple[int, ...] = (4, 4)
    table: dict = dataclasses.field(default_factory=dict)


def test_fields_become_options_with_their_types_defaults_and_help():
    parser = argparse.ArgumentParser()
    options.add_fields(parser, _Record, ("count", "rate", "name", "mode", "flag", "widths"))
    defaults = parser.parse_args([])
    assert vars(defaults) == {"count": 3, "rate": 0.5, "name": None, "mode": "a", "flag": True, "widths": (4, 4)}
    args = parser.parse_args("--count 5 --rate 2 --name x --mode b --no-flag --widths 1,2,3".split())
    assert vars(args) == {"count": 5, "rate": 2.0, "name": "x", "mode": "b", "flag": False, "widths": (1, 2, 3)}
    text = " ".join(parser.format_help().split())
    assert "--count COUNT how many" in text and "--name NAME" in text


@pytest.mark.parametrize("argv", [["--count", "x"], ["--mode", "c"], ["--widths", "1,a"]])
def test_a_bad_field_value_is_a_usage_error(argv, capsys):
    parser = argparse.ArgumentParser()
    options.add_fields(parser, _Record, ("count", "mode", "widths"))
    with pytest.raises(SystemExit):
        parser.parse_args(argv)
    assert argv[0] in capsys.readouterr().err


def test_bad_field_names_and_types_are_errors():
    with pytest.raises(ValueError, match="nope"):
        options.add_fields(argparse.ArgumentParser(), _Record, ("count", "nope"))
    with pytest.raises(ValueError, match="table"):
        options.add_fields(argparse.ArgumentParser(), _Record, ("table",))

    @dataclasses.dataclass
    class Odd:
        points: list = dataclasses.field(default=None)  # type: ignore[assignment]

    with pytest.raises(TypeError, match="--points"):
        options.add_fields(argparse.ArgumentParser(), Odd, ("points",))


def test_a_field_without_default_is_required_and_a_field_may_be_a_shared_option(capsys):
    @dataclasses.dataclass(frozen=True)
    class Run:
        name: str = dataclasses.field(metadata={"help": "one of %(names)s", "lists": {"names": ["a", "b"]}})
        seed: int = dataclasses.field(default=7, metadata={"option": options.SEED})
        quick: bool = dataclasses.field(default=False, metadata={"option": options.QUICK})

    parser = argparse.ArgumentParser()
    options.add_fields(parser, Run)
    assert vars(parser.parse_args(["--name", "x"])) == {"name": "x", "seed": 7, "quick": False}
    assert vars(parser.parse_args(["--name", "x", "--seed", "3", "--quick"])) == {"name": "x", "seed": 3, "quick": True}
    text = " ".join(parser.format_help().split())
    assert "one of a, b" in text and "seed of the first episode (default: 7)" in text  # the shared help
    with pytest.raises(SystemExit):
        parser.parse_args([])
    assert "--name" in capsys.readouterr().err

    @dataclasses.dataclass
    class Wrong:
        seeds: int = dataclasses.field(default=0, metadata={"option": options.SEED})

    with pytest.raises(ValueError, match="--seeds"):
        options.add_fields(argparse.ArgumentParser(), Wrong)


def test_evaluate_options_are_the_evaluate_configs_fields():
    """``consensus-env evaluate``'s options are :class:`EvaluateConfig`'s fields, in order: a typed
    command parses to the record built in Python, and the defaults are the record's."""
    from baselines.experiments.evaluate import EvaluateConfig, config_from_args
    from consensus_env.cli import build_parser

    def parse(*argv):
        return config_from_args(build_parser().parse_args(["evaluate", *argv]))

    assert parse("--operator", "pd", "--alpha", "0.05") == EvaluateConfig(operator="pd", alpha=0.05)
    typed = parse(
        *("--operator", "proportional", "--alpha", "0", "--controller", "kinematic", "--KI", "10"),
        *("--plant", "analytic", "--episodes", "3", "--seed", "5", "--target", "2.5,1", "--duration", "4"),
        *("--against", "pd", "--out", "r.json", "--json", "--record", "rec", "--video", "vid"),
        *("--weights", "effort=4e-3", "--certificates", "--no-progress"),
    )
    assert typed == EvaluateConfig(
        operator="proportional",
        alpha=0.0,
        controller="kinematic",
        KI=10.0,
        plant="analytic",
        episodes=3,
        seed=5,
        target=(2.5, 1.0),
        duration=4.0,
        against="pd",
        out="r.json",
        json=True,
        record="rec",
        video="vid",
        weights={"effort": 4e-3},
        certificates=True,
        no_progress=True,
    )
    assert parse("--operator", "trained", "--alpha", "1", "--algo", "sac", "--model", "m.zip") == EvaluateConfig(
        operator="trained", alpha=1.0, algo="sac", model="m.zip"
    )
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices["evaluate"]
    sub.format_help()
    flags = [a.option_strings[0] for a in sub._actions if a.option_strings[0] != "-h"]
    assert flags == ["--" + f.name.replace("_", "-") for f in dataclasses.fields(EvaluateConfig)]
    assert all(a.help for a in sub._actions)


def test_train_defaults_are_the_train_configs():
    """``consensus-env train`` with only the required options is ``TrainConfig``'s defaults."""
    pytest.importorskip("stable_baselines3")
    from baselines.training.cli import config_from_args
    from baselines.training.config import HYPERPARAMETERS, TrainConfig
    from consensus_env.cli import build_parser

    args = build_parser().parse_args(["train", "--alpha", "0.05", "--timesteps", "100000", "--seed", "0"])
    assert config_from_args(args) == TrainConfig(alpha=0.05, timesteps=100_000, seed=0)
    fields = {f.name: f for f in dataclasses.fields(TrainConfig)}
    assert [n for n in ("algo", "eval_episodes", *HYPERPARAMETERS) if not fields[n].metadata.get("help")] == []


def test_the_top_level_help_is_plain_text(capsys):
    """``consensus-env --help`` shows the module docstring's first line without its reST markup."""
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "consensus-env command" in out and "``" not in out


def test_the_record_actions_give_tuples_and_mappings():
    """StoreTuple: the values after one flag as a tuple; AppendTuple: every repeat of a flag, in
    order, as a tuple (the default when it is absent); CollectSet: repeated NAME=VALUE as a
    mapping of literals, a NAME given twice or a malformed item a usage error."""
    parser = argparse.ArgumentParser(exit_on_error=False)
    parser.add_argument("--many", action=options.StoreTuple, type=int, default=None)
    parser.add_argument("--each", action=options.AppendTuple, choices=("a", "b"), default=("z",))
    parser.add_argument("--set", action=options.CollectSet, default=None)
    args = parser.parse_args(["--many", "3", "1", "--each", "b", "--each", "a", "--each", "b"])
    assert (args.many, args.each, args.set) == ((3, 1), ("b", "a", "b"), None)
    assert parser.parse_args([]).each == ("z",)
    assert parser.parse_args(["--set", "x=1", "--set", "y=(1, 2)", "--set", "z=word"]).set == {
        "x": 1,
        "y": (1, 2),
        "z": "word",
    }
    for bad, words in ((["--set", "x=1", "--set", "x=2"], "--set x given twice"), (["--set", "x"], "NAME=VALUE")):
        with pytest.raises(argparse.ArgumentError, match=words):
            parser.parse_args(bad)
