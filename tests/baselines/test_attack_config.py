"""``consensus-env attack``'s options are the fields of :class:`AttackConfig`: a typed command
parses to the record built in Python, the record's defaults are :func:`attack`'s (one cell) and
:func:`attack_sweep`'s (``--sweep``), the command runs the attack with the record's arguments, a
field of the other mode is refused naming its options, and a bad value is a usage error."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

import baselines.experiments.attack as atk
from baselines.experiments.attack import AttackConfig, config_from_args
from baselines.experiments.attack_config import SWEEP_ONLY
from baselines.experiments.attack_search import attack as search_attack
from consensus_env.cli import build_parser, main
from consensus_env.scenarios import PAPER_NOISE, configuration

#: A command line giving every option a value other than its default, and the record it stands for.
TYPED = [
    *("--config", "paper", "--alpha", "2", "--controller", "kinematic", "--KI", "5", "--network", "lossy"),
    *("--arms", "0,3", "--signal", "open", "--segments", "4", "--generations", "3", "--popsize", "5"),
    *("--episodes", "1", "--seed", "7", "--sigma0", "0.2", "--engage-time", "1", "--duration", "2", "--no-noise"),
    *("--set", "torque_limit=400", "--set", "iterations=10", "--out", "o", "--no-confirm", "--sweep"),
    *("--alphas", "10,1", "--KIs", "", "--arms-sets", "0", "0,1", "--backend", "ray", "--workers", "1"),
    *("--address", "auto", "--no-progress"),
]
TYPED_RECORD = AttackConfig(
    config="paper",
    alpha=2.0,
    controller="kinematic",
    KI=5.0,
    network="lossy",
    arms=(0, 3),
    signal="open",
    segments=4,
    generations=3,
    popsize=5,
    episodes=1,
    seed=7,
    sigma0=0.2,
    engage_time=1.0,
    duration=2.0,
    no_noise=True,
    set={"torque_limit": 400, "iterations": 10},
    out="o",
    no_confirm=True,
    sweep=True,
    alphas=(10.0, 1.0),
    KIs=(),
    arms_sets=((0,), (0, 1)),
    backend="ray",
    workers=1,
    address="auto",
    no_progress=True,
)
#: A single attack's command (no option of the sweep) and the same with --sweep (no option of one cell).
ONE = ["--config", "paper", "--alpha", "2", "--arms", "0,3", "--set", "torque_limit=400", "--no-noise", "--out", "o"]
SWEEP = ["--sweep", "--alphas", "10", "--KIs", "", "--arms-sets", "0,1", "--backend", "ray", "--out", "s"]


def _parse(*argv):
    return config_from_args(build_parser().parse_args(["attack", *argv]))


def _subparser():
    parser = build_parser()
    return next(a for a in parser._actions if a.dest == "command").choices["attack"]


def test_a_typed_command_parses_to_the_record_built_in_python():
    assert _parse("--out", "o") == AttackConfig(out="o")
    default = AttackConfig(out="o")
    same = [
        f.name for f in dataclasses.fields(AttackConfig) if getattr(TYPED_RECORD, f.name) == getattr(default, f.name)
    ]
    assert same == ["out"]  # the typed command sets every option (out has no default)
    assert _parse(*TYPED) == TYPED_RECORD
    assert _parse("--out", "o", "--arms-sets", "1,2", "--KIs", "10").arms_sets == ((1, 2),)


def test_out_is_required():
    with pytest.raises(TypeError):
        AttackConfig()
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["attack"])
    assert exc.value.code == 2


def test_the_options_are_the_fields_in_order_each_with_its_help():
    sub = _subparser()
    sub.format_help()
    flags = [a.option_strings[0] for a in sub._actions if a.option_strings[0] != "-h"]
    assert flags == ["--" + f.name.replace("_", "-") for f in dataclasses.fields(AttackConfig)]
    assert all(a.help for a in sub._actions)
    (group,) = [g for g in sub._action_groups if g.title == "the attack over the sweep"]
    names = [f.name for f in dataclasses.fields(AttackConfig)]
    assert [a.dest for a in group._group_actions] == names[names.index("sweep") :]


def test_the_records_defaults_are_the_attacks():
    """``AttackConfig(out=...)`` stands for ``attack()`` with that ``out_dir`` (and the progress
    shown, as a command does); with ``sweep`` for ``attack_sweep()``, whose settings are attack()'s."""
    params = inspect.signature(search_attack).parameters
    kwargs = AttackConfig(out="o").kwargs()
    assert set(kwargs) == set(params)
    assert (kwargs.pop("out_dir"), kwargs.pop("progress")) == ("o", True)
    assert kwargs == {name: params[name].default for name in kwargs}
    assert kwargs["noise"] == PAPER_NOISE and kwargs["config"] == "robust" and kwargs["arms"] == (0,)

    sweep = inspect.signature(atk.attack_sweep).parameters
    kwargs = AttackConfig(out="o", sweep=True).kwargs()
    own = {name: p.default for name, p in sweep.items() if p.kind is p.KEYWORD_ONLY}
    cell = {"alpha", "controller", "KI", "arms", "out_dir", "progress"}
    assert set(kwargs) == {"out_dir", *own, *(set(params) - cell)}
    assert (kwargs.pop("out_dir"), kwargs.pop("progress")) == ("o", True)
    assert kwargs == {
        **{n: params[n].default for n in params if n not in cell},
        **{n: own[n] for n in own if n != "progress"},
    }


def test_the_record_names_the_attacks_arguments():
    one = dataclasses.replace(TYPED_RECORD, config="robust", **_one_cell_only()).kwargs()
    robust = configuration("robust")
    assert robust and one["config"] == {**robust, "torque_limit": 400, "iterations": 10}  # --set over the fields
    assert (one["noise"], one["confirm"], one["progress"], one["out_dir"]) == (None, False, False, "o")
    assert (one["alpha"], one["controller"], one["KI"], one["arms"]) == (2.0, "kinematic", 5.0, (0, 3))
    assert not {"out", "no_noise", "no_confirm", "no_progress", "set", "sweep"} & set(one)
    assert AttackConfig(out="o", config="paper").kwargs()["config"] == "paper"  # no change: the name
    sweep = dataclasses.replace(TYPED_RECORD, alpha=None, controller=None, KI=None, arms=None, workers=None).kwargs()
    assert {k: sweep[k] for k in ("alphas", "KIs", "arms_sets", "backend", "workers", "address")} == {
        "alphas": (10.0, 1.0),
        "KIs": (),
        "arms_sets": ((0,), (0, 1)),
        "backend": "ray",
        "workers": None,
        "address": "auto",
    }
    assert (sweep["noise"], sweep["confirm"], sweep["progress"], sweep["out_dir"]) == (None, False, False, "o")
    assert sweep["config"] == {"torque_limit": 400, "iterations": 10}  # paper's fields are none
    assert {k: sweep[k] for k in one if k in sweep and k != "config"} == {
        k: one[k] for k in one if k in sweep and k != "config"
    }


def _one_cell_only():
    """TYPED_RECORD's sweep fields back to their defaults (None)."""
    return {name: None for name in SWEEP_ONLY} | {"sweep": False}


@pytest.mark.parametrize(
    "record, flags",
    [
        (AttackConfig(out="o", alphas=(1.0,), workers=2), "--alphas, --workers: only with --sweep"),
        (AttackConfig(out="o", sweep=True, alpha=1.0, arms=(1,)), "--alpha, --arms set(s) one cell's attack"),
        (AttackConfig(out="o", sweep=True, alphas=(), KIs=()), "--alphas and --KIs give no cell"),
        (AttackConfig(out="o", sweep=True, arms_sets=((0,), (0,))), "--arms-sets: "),
        (AttackConfig(out="o", sweep=True, address="auto"), "--backend, --workers, --address: "),
    ],
)
def test_a_field_of_the_other_mode_is_refused_naming_its_options(record, flags):
    with pytest.raises(ValueError) as exc:
        record.kwargs()
    assert str(exc.value).startswith(flags)


def test_the_command_runs_the_attack_with_the_records_arguments(monkeypatch, capsys):
    calls = []

    def fake(name):
        def call(*args, **kwargs):
            calls.append((name, args, kwargs))
            raise ValueError("stop here")

        return call

    monkeypatch.setattr(atk, "attack", fake("attack"))
    monkeypatch.setattr(atk, "attack_sweep", fake("attack_sweep"))
    assert main(["attack", *ONE]) == 2
    assert "consensus-env attack: stop here" in capsys.readouterr().err
    assert main(["attack", *SWEEP]) == 2
    assert main(["attack", "--out", "d"]) == 2
    assert calls == [
        ("attack", (), _parse(*ONE).kwargs()),
        ("attack_sweep", (), _parse(*SWEEP).kwargs()),
        ("attack", (), AttackConfig(out="d").kwargs()),
    ]
    assert calls[0][2]["config"]["torque_limit"] == 400 and calls[0][2]["noise"] is None
    assert calls[1][2]["arms_sets"] == ((0, 1),) and calls[1][2]["KIs"] == () and calls[1][2]["backend"] == "ray"


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--arms", "a"], "--arms"),
        (["--set", "bogus"], "--set"),
        (["--set", "a=1", "--set", "a=2"], "--set a given twice"),
        (["--generations", "-1"], "--generations"),
        (["--segments", "x"], "--segments"),
        (["--signal", "nope"], "--signal"),
        (["--arms-sets", "7"], "--arms-sets"),
        (["--alphas", "-1"], "--alphas"),
        (["--network", "nope"], "--network"),
        (["--controller", "nope"], "--controller"),
    ],
)
def test_a_bad_value_is_a_one_line_usage_error_naming_the_option(argv, flag, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["attack", *argv, "--out", "o"])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0].startswith("usage: consensus-env attack")
    assert lines[-1].startswith("consensus-env attack: error: ") and flag in lines[-1]
    assert not any("Traceback" in line for line in lines)


@pytest.mark.parametrize("command", ["attack", "reproduce"])
def test_the_config_help_lists_every_named_configuration_one_added_later_included(command, monkeypatch):
    """``--config``'s help names the configurations of ``CONFIGURATIONS`` when it is printed
    (tank and guarded among them), and one added after the parser was built, which the run's
    :func:`configuration` then accepts by name."""
    from consensus_env import scenarios

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    monkeypatch.setitem(scenarios.CONFIGURATIONS, "stiff", {"alpha": 1.0})
    text = " ".join(sub.format_help().split())
    assert "(paper, robust, tank, guarded, stiff" in text
    assert configuration("stiff") == {"alpha": 1.0}
