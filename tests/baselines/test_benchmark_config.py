"""``consensus-env benchmark``'s options are the fields of :class:`BenchmarkConfig`: a typed command
parses to the record built in Python, the record's defaults are :func:`benchmark`'s, the command
runs the benchmark with the record's arguments, and the configurations its help lists are live."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

import baselines.experiments.benchmark as bm
from baselines.experiments.benchmark import BenchmarkConfig, config_from_args
from consensus_env.cli import build_parser, main

#: A command line giving every option a value other than its default, and the record it stands for.
TYPED = [
    *("--quick", "--out", "o", "--backend", "ray", "--address", "auto", "--episodes", "3", "--seed", "5"),
    *("--duration", "4", "--target", "2.5,1", "--plant", "analytic", "--network", "jitter"),
    *("--configs", "paper,robust", "--operators", "zero,pd", "--joint-pd", "12,15", "--certificates"),
    *("--weights", "effort=4e-3", "--workers", "1", "--no-figures", "--no-progress"),
]
TYPED_RECORD = BenchmarkConfig(
    quick=True,
    out="o",
    backend="ray",
    address="auto",
    episodes=3,
    seed=5,
    duration=4.0,
    target=(2.5, 1.0),
    plant="analytic",
    network="jitter",
    configs=("paper", "robust"),
    operators=("zero", "pd"),
    joint_pd=(12.0, 15.0),
    certificates=True,
    weights={"effort": 4e-3},
    workers=1,
    no_figures=True,
    no_progress=True,
)


def _parse(*argv):
    return config_from_args(build_parser().parse_args(["benchmark", *argv]))


def _subparser():
    parser = build_parser()
    return next(a for a in parser._actions if a.dest == "command").choices["benchmark"]


def test_a_typed_command_parses_to_the_record_built_in_python():
    assert _parse() == BenchmarkConfig()
    default = BenchmarkConfig()
    same = [
        f.name for f in dataclasses.fields(BenchmarkConfig) if getattr(TYPED_RECORD, f.name) == getattr(default, f.name)
    ]
    assert same == []  # the typed command sets every option
    assert _parse(*TYPED) == TYPED_RECORD
    assert _parse("--target", "random", "--joint-pd", "20") == BenchmarkConfig(target="random", joint_pd=(20.0,))


def test_the_options_are_the_fields_in_order_each_with_its_help():
    sub = _subparser()
    sub.format_help()
    flags = [a.option_strings[0] for a in sub._actions if a.option_strings[0] != "-h"]
    assert flags == ["--" + f.name.replace("_", "-") for f in dataclasses.fields(BenchmarkConfig)]
    assert all(a.help for a in sub._actions)


def test_the_records_defaults_are_the_benchmarks():
    """``BenchmarkConfig()`` stands for ``benchmark()`` with no arguments; the benchmark's only
    parameters without an option are the swept gains."""
    params = inspect.signature(bm.benchmark).parameters
    kwargs = BenchmarkConfig().kwargs()
    assert set(kwargs) <= set(params)
    assert set(params) - set(kwargs) == {"alphas", "KIs"}
    assert kwargs == {name: params[name].default for name in kwargs}


def test_the_record_names_the_benchmarks_arguments():
    kwargs = TYPED_RECORD.kwargs()
    assert {k: kwargs[k] for k in ("out_dir", "joint_pd_KDs", "figures", "progress")} == {
        "out_dir": "o",
        "joint_pd_KDs": (12.0, 15.0),
        "figures": False,
        "progress": False,
    }
    assert not {"out", "joint_pd", "no_figures", "no_progress"} & set(kwargs)
    assert kwargs["configs"] == ("paper", "robust") and kwargs["weights"] == {"effort": 4e-3}


def test_the_command_runs_the_benchmark_with_the_records_arguments(monkeypatch, capsys):
    calls = []

    def fake(*args, **kwargs):
        calls.append((args, kwargs))
        raise ValueError("stop here")

    monkeypatch.setattr(bm, "benchmark", fake)
    assert main(["benchmark", *TYPED]) == 2
    assert "consensus-env benchmark: stop here" in capsys.readouterr().err
    assert calls == [((), TYPED_RECORD.kwargs())]
    assert main(["benchmark"]) == 2
    assert calls[1] == ((), dict(BenchmarkConfig().kwargs()))
    assert calls[1][1]["out_dir"] == bm.DEFAULT_OUT and calls[1][1]["figures"] and calls[1][1]["progress"]


def test_a_configuration_registered_after_the_parser_is_built_is_listed_and_accepted(monkeypatch):
    from consensus_env import scenarios

    sub = _subparser()
    before = list(scenarios.CONFIGURATIONS)
    monkeypatch.setitem(scenarios.CONFIGURATIONS, "stiff", {"alpha": 1.0})
    assert "from " + ", ".join([*before, "stiff"]) in " ".join(sub.format_help().split())
    assert sub.parse_args(["--configs", "paper,stiff"]).configs == ("paper", "stiff")


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--configs", "paper,nope"], "--configs"),
        (["--joint-pd", "5"], "--joint-pd"),
        (["--joint-pd", "a"], "--joint-pd"),
        (["--target", "1,2,3"], "--target"),
        (["--weights", "effort"], "--weights"),
        (["--network", "nope"], "--network"),
    ],
)
def test_a_bad_value_is_a_one_line_usage_error_naming_the_option(argv, flag, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["benchmark", *argv])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0].startswith("usage: consensus-env benchmark")
    assert lines[-1].startswith("consensus-env benchmark: error: ") and flag in lines[-1]
    assert not any("Traceback" in line for line in lines)
