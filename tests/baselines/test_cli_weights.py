"""``--weights TERM=W,...`` on ``benchmark`` and ``train``: the reward terms' weights of the env,
checked by the reward registry's rule; each return is recomputed here from the closed form
``return = -(w_track * tracking + w_effort * effort_l2)`` of the run at the default weights."""

from __future__ import annotations

import json

import pytest

from consensus_env.cli import build_parser, main
from consensus_env.rewards import default_weights


def _tracking(episode: dict, w_effort: float) -> float:
    """The weighted tracking cost of an episode at the default weights: its return less the effort's."""
    return -(episode["return"] + w_effort * episode["effort_l2"])


def test_benchmark_weights_move_each_cells_return_by_the_closed_form(tmp_path, capsys):
    w_effort = default_weights()["effort"]
    argv = ["benchmark", "--quick", "--operators", "pd", "--duration", "1", "--plant", "analytic"]
    argv += ["--workers", "1", "--no-figures", "--no-progress"]
    cells = {}
    for label, extra in (("default", []), ("heavy", ["--weights", "effort=4e-3"])):
        out = tmp_path / label
        assert main([*argv, *extra, "--out", str(out)]) == 0
        capsys.readouterr()
        cells[label] = {p.name: json.loads(p.read_text()) for p in sorted((out / "cells").glob("*.json"))}
        settings = json.loads((out / "results.json").read_text())["settings"]
        assert settings["weights"] == (None if label == "default" else {"effort": 4e-3})
    # a weighted cell's file is the default cell's name behind the weights
    assert cells["heavy"].keys() == {f"weights-effort0.004_{n}" for n in cells["default"]}
    assert len(cells["default"]) == 5
    for name, d in cells["default"].items():
        h = cells["heavy"][f"weights-effort0.004_{name}"]
        assert "weights" not in d["settings"] and h["settings"]["weights"] == {"effort": 4e-3}
        for de, he in zip(d["result"]["per_episode"], h["result"]["per_episode"], strict=True):
            assert he["effort_l2"] == de["effort_l2"]  # the same episode; only the price of effort moves
            expected = -(_tracking(de, w_effort) + 4e-3 * de["effort_l2"])
            assert he["return"] == pytest.approx(expected, rel=1e-12, abs=1e-12)
            assert he["return"] < de["return"]


def test_a_benchmark_cell_of_other_weights_is_recomputed_and_kept_beside_the_default(tmp_path, capsys):
    argv = ["benchmark", "--quick", "--operators", "pd", "--duration", "0.5", "--plant", "analytic"]
    argv += ["--workers", "1", "--no-figures", "--no-progress", "--out", str(tmp_path)]
    assert main([*argv, "--weights", "effort=4e-3"]) == 0
    assert "5 cell(s) computed, 0 reused" in capsys.readouterr().out
    assert main([*argv, "--weights", "effort=4e-3"]) == 0
    assert "0 cell(s) computed, 5 reused" in capsys.readouterr().out
    assert main(argv) == 0
    assert "5 cell(s) computed, 0 reused" in capsys.readouterr().out
    # both kinds of cell now live side by side: neither run overwrote the other's files
    assert len(list((tmp_path / "cells").glob("*.json"))) == 10
    assert main([*argv, "--weights", "effort=4e-3"]) == 0
    assert "0 cell(s) computed, 5 reused" in capsys.readouterr().out
    assert main(argv) == 0
    assert "0 cell(s) computed, 5 reused" in capsys.readouterr().out


@pytest.mark.parametrize(
    "value, words",
    [
        ("effort=-1", "weights['effort']"),
        ("nope=1", "nope"),
        ("effort=1,effort=2", "--weights"),
        ("effort", "--weights"),
    ],
)
def test_benchmark_rejects_bad_weights_naming_them(value, words, capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["benchmark", "--weights", value])
    assert exc.value.code == 2 and words in capsys.readouterr().err


# --- train ------------------------------------------------------------------------------------------
TRAIN = ["train", "--algo", "cmaes", "--alpha", "0.05", "--timesteps", "10", "--seed", "0", "--eval-episodes", "2"]


def _train_config(*extra):
    pytest.importorskip("stable_baselines3")  # the train command's parser requires the extra
    from baselines.training.cli import config_from_args

    return config_from_args(build_parser().parse_args([*TRAIN, *extra]))


def test_train_weights_are_the_configs_field_and_its_envs_weights():
    cfg = _train_config("--weights", "effort=4e-3,track=2")
    assert cfg.weights == {"effort": 4e-3, "track": 2.0}
    assert cfg.env_options()["weights"] == {"effort": 4e-3, "track": 2.0}
    assert "weights" not in _train_config().env_options() and "weights" not in _train_config().to_json()
    # the recorded command reproduces the record
    from baselines.training.cli import config_from_args

    command = cfg.command("runs/x").split()
    assert command[:2] == ["consensus-env", "train"] and "--weights" in command
    assert config_from_args(build_parser().parse_args(command[1:])) == cfg


def test_train_weights_move_the_held_out_return_by_the_closed_form():
    """The held-out evaluation of a run (:func:`~baselines.training.config.evaluate_policy`) of the
    PD operator, at ``--weights effort=4e-3`` and at the default weights, on the same seeds."""
    from baselines.training.config import evaluate_policy

    w_effort = default_weights()["effort"]
    default = evaluate_policy("pd", _train_config())["per_episode"]
    heavy = evaluate_policy("pd", _train_config("--weights", "effort=4e-3"))["per_episode"]
    assert len(default) == len(heavy) == 2
    for d, h in zip(default, heavy):
        assert h["effort_l2"] == d["effort_l2"] and h["seed"] == d["seed"]
        assert h["return"] == pytest.approx(-(_tracking(d, w_effort) + 4e-3 * d["effort_l2"]), rel=1e-12, abs=1e-12)
    # --w-effort is the alias: the same weights, the same returns
    alias = evaluate_policy("pd", _train_config("--w-effort", "4e-3"))["per_episode"]
    assert [a["return"] for a in alias] == [h["return"] for h in heavy]


def test_train_weight_and_its_alias_together_is_a_usage_error_naming_both(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    rc = main([*TRAIN, "--weights", "effort=4e-3", "--w-effort", "1e-3", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "weights['effort']" in err and "w_effort" in err
    assert not (tmp_path / "run").exists()  # refused before anything is written


@pytest.mark.parametrize("value, words", [("effort=-1", "weights['effort']"), ("nope=1", "nope")])
def test_train_rejects_bad_weights_naming_them(value, words, capsys):
    pytest.importorskip("stable_baselines3")
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([*TRAIN, "--weights", value])
    assert exc.value.code == 2 and words in capsys.readouterr().err
