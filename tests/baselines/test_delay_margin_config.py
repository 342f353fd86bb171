"""``consensus-env delay-margin``'s options are the fields of :class:`DelayMarginConfig`: a typed
command parses to the record built in Python, the record's defaults are :func:`study`'s, the
command runs the study with the record's arguments, and a bad value is a usage error."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

import baselines.experiments.delay_margin as dm
from baselines.experiments.delay_margin import DEFAULTS, DelayMarginConfig, config_from_args
from consensus_env.cell import ALPHAS, KIS
from consensus_env.cli import build_parser, main

#: A command line giving every option a value other than its default, and the record it stands for.
TYPED = [
    *("--alphas", "10,0.5", "--KIs", "", "--episodes", "2", "--seed", "3", "--plant", "pymunk"),
    *("--duration", "4", "--window", "1.5", "--tol", "0.5", "--max-delay", "0.6", "--resolution", "0.1"),
    *("--lag", "0.2", "--confirm", "dynamic_alpha-10,dynamic_alpha-0.5", "--out", "o", "--backend", "ray"),
    *("--workers", "1", "--address", "auto", "--no-figures", "--no-progress"),
]
TYPED_RECORD = DelayMarginConfig(
    alphas=(10.0, 0.5),
    KIs=(),
    episodes=2,
    seed=3,
    plant="pymunk",
    duration=4.0,
    window=1.5,
    tol=0.5,
    max_delay=0.6,
    resolution=0.1,
    lag=0.2,
    confirm=("dynamic_alpha-10", "dynamic_alpha-0.5"),
    out="o",
    backend="ray",
    workers=1,
    address="auto",
    no_figures=True,
    no_progress=True,
)


def _parse(*argv):
    return config_from_args(build_parser().parse_args(["delay-margin", *argv]))


def _subparser():
    parser = build_parser()
    return next(a for a in parser._actions if a.dest == "command").choices["delay-margin"]


def test_a_typed_command_parses_to_the_record_built_in_python():
    assert _parse() == DelayMarginConfig()
    default = DelayMarginConfig()
    same = [
        f.name
        for f in dataclasses.fields(DelayMarginConfig)
        if getattr(TYPED_RECORD, f.name) == getattr(default, f.name)
    ]
    assert same == []  # the typed command sets every option
    assert _parse(*TYPED) == TYPED_RECORD
    assert _parse("--confirm", "", "--alphas", "1").confirm == () and _parse("--alphas", "1").alphas == (1.0,)


def test_the_options_are_the_fields_in_order_each_with_its_help():
    sub = _subparser()
    sub.format_help()
    flags = [a.option_strings[0] for a in sub._actions if a.option_strings[0] != "-h"]
    assert flags == ["--" + f.name.replace("_", "-") for f in dataclasses.fields(DelayMarginConfig)]
    assert all(a.help for a in sub._actions)


def test_the_records_defaults_are_the_studys():
    """``DelayMarginConfig()`` stands for ``study(DEFAULT_OUT)``: the study's keyword defaults, and
    for its settings (plant, duration, window, tol, lag) those it runs with (:data:`DEFAULTS`)."""
    params = inspect.signature(dm.study).parameters
    kwargs = DelayMarginConfig().kwargs()
    named = {n: p.default for n, p in params.items() if p.kind is p.KEYWORD_ONLY}
    settings = set(kwargs) - set(named) - {"out"}
    assert settings == {"plant", "duration", "window", "tol", "lag"}
    assert kwargs == {"out": dm.DEFAULT_OUT, **named, **{k: DEFAULTS[k] for k in settings}}
    assert (kwargs["alphas"], kwargs["KIs"]) == (ALPHAS, KIS) and kwargs["out"] == "delay_margin_out"


def test_the_record_names_the_studys_arguments():
    kwargs = TYPED_RECORD.kwargs()
    assert (kwargs["figures"], kwargs["progress"], kwargs["out"]) == (False, False, "o")
    assert not {"no_figures", "no_progress"} & set(kwargs)
    assert kwargs["confirm"] == ("dynamic_alpha-10", "dynamic_alpha-0.5") and kwargs["KIs"] == ()


def test_the_command_runs_the_study_with_the_records_arguments(monkeypatch, capsys):
    calls = []

    def fake(*args, **kwargs):
        calls.append((args, kwargs))
        raise ValueError("stop here")

    monkeypatch.setattr(dm, "study", fake)
    assert main(["delay-margin", *TYPED]) == 2
    assert "consensus-env delay-margin: stop here" in capsys.readouterr().err
    assert main(["delay-margin"]) == 2
    assert calls == [((), TYPED_RECORD.kwargs()), ((), DelayMarginConfig().kwargs())]
    assert calls[1][1]["out"] == dm.DEFAULT_OUT and calls[1][1]["figures"] and calls[1][1]["progress"]


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--alphas", "x"], "--alphas"),
        (["--KIs", "1,a"], "--KIs"),
        (["--window", "x"], "--window"),
        (["--episodes", "x"], "--episodes"),
        (["--plant", "nope"], "--plant"),
        (["--workers", "0"], "--workers"),
    ],
)
def test_a_bad_value_is_a_one_line_usage_error_naming_the_option(argv, flag, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["delay-margin", *argv])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0].startswith("usage: consensus-env delay-margin")
    assert lines[-1].startswith("consensus-env delay-margin: error: ") and flag in lines[-1]
    assert not any("Traceback" in line for line in lines)
