"""``consensus-env networks``'s options are the fields of :class:`NetworksConfig`: a typed command
parses to the record built in Python, the record's defaults are :func:`run_studies`'s, the
command runs the studies with the record's arguments, and a bad value is a usage error."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

import consensus_env.apps.networks as nw
from consensus_env.apps.networks import STUDIES, NetworksConfig, config_from_args
from consensus_env.cli import build_parser, main

#: A command line giving every option a value other than its default, and the record it stands for.
TYPED = [
    *("--study", "effort", "--study", "alpha0", "--plant", "analytic", "--out", "o", "--quick"),
    *("--backend", "ray", "--workers", "1", "--address", "auto", "--no-figures", "--no-progress"),
]
TYPED_RECORD = NetworksConfig(
    study=("effort", "alpha0"),
    plant="analytic",
    out="o",
    quick=True,
    backend="ray",
    workers=1,
    address="auto",
    no_figures=True,
    no_progress=True,
)


def _parse(*argv):
    return config_from_args(build_parser().parse_args(["networks", *argv]))


def _subparser():
    parser = build_parser()
    return next(a for a in parser._actions if a.dest == "command").choices["networks"]


def test_a_typed_command_parses_to_the_record_built_in_python():
    assert _parse() == NetworksConfig()
    default = NetworksConfig()
    same = [
        f.name for f in dataclasses.fields(NetworksConfig) if getattr(TYPED_RECORD, f.name) == getattr(default, f.name)
    ]
    assert same == []  # the typed command sets every option
    assert _parse(*TYPED) == TYPED_RECORD
    assert _parse("--study", "switching").study == ("switching",)


def test_the_options_are_the_fields_in_order_each_with_its_help():
    sub = _subparser()
    sub.format_help()
    flags = [a.option_strings[0] for a in sub._actions if a.option_strings[0] != "-h"]
    assert flags == ["--" + f.name.replace("_", "-") for f in dataclasses.fields(NetworksConfig)]
    assert all(a.help for a in sub._actions)


def test_the_records_defaults_are_the_runners():
    """``NetworksConfig()`` stands for ``run_studies(DEFAULT_OUT)`` with the progress shown (as a
    command does; the function's own default hides it)."""
    params = inspect.signature(nw.run_studies).parameters
    kwargs = NetworksConfig().kwargs()
    assert set(kwargs) == set(params)
    assert (kwargs.pop("out"), kwargs.pop("progress")) == ("docs/img", True)
    assert kwargs == {name: params[name].default for name in kwargs}
    assert kwargs["studies"] == ("alpha0", "alpha10", "switching", "effort") == STUDIES


def test_the_record_names_the_runners_arguments():
    kwargs = TYPED_RECORD.kwargs()
    assert {k: kwargs[k] for k in ("studies", "figures", "progress", "out")} == {
        "studies": ("effort", "alpha0"),
        "figures": False,
        "progress": False,
        "out": "o",
    }
    assert not {"study", "no_figures", "no_progress"} & set(kwargs)


def test_the_command_runs_the_studies_with_the_records_arguments(monkeypatch, capsys):
    calls = []

    def fake(*args, **kwargs):
        calls.append((args, kwargs))
        raise ValueError("stop here")

    monkeypatch.setattr(nw, "run_studies", fake)
    assert main(["networks", *TYPED]) == 2
    assert "consensus-env networks: stop here" in capsys.readouterr().err
    assert main(["networks"]) == 2
    assert calls == [((), TYPED_RECORD.kwargs()), ((), NetworksConfig().kwargs())]
    assert calls[1][1]["studies"] == STUDIES and calls[1][1]["figures"] and calls[1][1]["progress"]


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--study", "nope"], "--study"),
        (["--plant", "nope"], "--plant"),
        (["--workers", "0"], "--workers"),
        (["--backend", "spark"], "--backend"),
    ],
)
def test_a_bad_value_is_a_one_line_usage_error_naming_the_option(argv, flag, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["networks", *argv])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0].startswith("usage: consensus-env networks")
    assert lines[-1].startswith("consensus-env networks: error: ") and flag in lines[-1]
    assert not any("Traceback" in line for line in lines)
