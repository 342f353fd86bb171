"""``--config NAME|FILE`` and ``--set NAME=VALUE`` on ``consensus-env train`` and ``evaluate``
(the options ``attack``, ``reproduce`` and ``play`` share), and ``evaluate --against-config``:
the episodes are the Python API's under the same Scenario fields, the recorded training command
reproduces the configuration, and a field given twice or a bad name is a one-line usage error."""

from __future__ import annotations

import json
import shlex

import numpy as np
import pytest

import consensus_env as ce
from consensus_env.cli import build_parser, main

pytest.importorskip("stable_baselines3")  # the train command's module needs it

from baselines.experiments.evaluate import evaluate  # noqa: E402
from baselines.training.cli import config_from_args  # noqa: E402

TRAIN = ["train", "--algo", "cmaes", "--alpha", "0.05", "--timesteps", "1000", "--seed", "1"]
#: GUARDED with an empty tank: PD's injecting force is cut, so its episodes differ from the paper's
EMPTY = {**ce.scenarios.GUARDED, "port_energy": 0.0, "port_refill": 0.0}
EVAL = ["evaluate", "--operator", "pd", "--alpha", "0.05", "--plant", "analytic", "--episodes", "2"]
EVAL += ["--duration", "3", "--json", "--no-progress"]


def test_train_takes_a_configuration_and_its_command_reproduces_it():
    args = build_parser().parse_args([*TRAIN, "--config", "guarded", "--set", "port_refill=0.25"])
    cfg = config_from_args(args)
    assert cfg.env_kwargs == {**ce.scenarios.GUARDED, "port_refill": 0.25}
    command = cfg.command("runs/x")
    assert "--set port_refill=0.25" in command and "--config" not in command  # the fields, resolved
    again = config_from_args(build_parser().parse_args(shlex.split(command)[1:]))
    assert again == cfg
    assert config_from_args(build_parser().parse_args(TRAIN)).env_kwargs == {}  # the paper's by default


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--set", "plant='pymunk'", "--plant", "analytic"], "plant is given by --config/--set and by --plant"),
        (["--config", "nope"], "config must be one of"),
        (["--set", "alpha=1.0"], "give ['alpha'] as arguments of their own"),
    ],
)
def test_train_refuses_a_field_given_twice_or_a_bad_configuration(extra, message, capsys):
    assert main([*TRAIN, *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("consensus-env train: ") and message in err[0]


def _json_out(capsys, argv) -> dict:
    code = main(argv)
    out = capsys.readouterr().out
    assert code == 0, out
    return json.loads(out)


def test_evaluate_under_a_configuration_is_the_python_api_under_its_fields(capsys):
    got = _json_out(capsys, [*EVAL, "--config", "guarded", "--set", "port_energy=0.0", "--set", "port_refill=0.0"])
    kw = dict(alpha=0.05, plant="analytic", episodes=2, seed=0, duration=3.0)
    here = evaluate("pd", **kw, **EMPTY)
    paper = evaluate("pd", **kw)
    returns = [e["return"] for e in got["per_episode"]]
    assert returns == [e["return"] for e in here["per_episode"]]
    assert not np.allclose(returns, [e["return"] for e in paper["per_episode"]])  # the fields mattered


def test_evaluate_against_a_configuration_pairs_the_same_operator_under_each(capsys):
    argv = [*EVAL, "--config", "guarded", "--set", "port_energy=0.0", "--set", "port_refill=0.0"]
    got = _json_out(capsys, [*argv, "--against-config", "paper"])
    kw = dict(alpha=0.05, plant="analytic", episodes=2, seed=0, duration=3.0)
    mine = [e["return"] for e in evaluate("pd", **kw, **EMPTY)["per_episode"]]
    ref = [e["return"] for e in evaluate("pd", **kw)["per_episode"]]
    assert [e["return"] for e in got["against"]["per_episode"]] == ref
    assert got["paired"]["metrics"]["return"]["mean"] == pytest.approx(np.mean(np.subtract(mine, ref)), rel=1e-12)
    label = ce.scenarios.configuration_label(EMPTY)
    assert got["label"] == f"pd [{label}]" and got["against"]["label"] == "pd [paper]"


def test_evaluate_refuses_a_bad_configuration_in_one_line(capsys):
    assert main([*EVAL, "--config", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("consensus-env evaluate: ") and "config must be one of" in err[0]
