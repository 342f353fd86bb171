"""A deep residual on the cell's shipped CMA-ES operator (``TrainConfig.base="cmaes"``): it
starts as that operator exactly, its model file carries the operator's weights (it loads with
nothing else shipped), and a cell with no CMA-ES operator is refused by name."""

import numpy as np
import pytest

from baselines.policies import trained as trained_mod
from baselines.policies.linear import LinearOperator, linear_actions
from baselines.policies.trained import base_policy, base_record, trained_policy
from baselines.training.config import TrainConfig
from consensus_env.cell import Cell
from consensus_env.envs.core import OBS

SHORT = dict(duration=2.0, engage_time=1.0, plant="analytic", substeps=1)


def _obs(n=16, seed=7):
    return np.random.default_rng(seed).uniform(-0.5, 0.5, size=(n, OBS.LOCAL_SIZE)).astype(np.float32)


def test_the_cmaes_base_is_the_cells_shipped_operator_and_its_record_rebuilds_it():
    from baselines.training.records import base_operator

    for cell in (Cell("dynamic", 0.05), Cell("kinematic", 0.0, 1.0)):
        cfg = TrainConfig(algo="sac", base="cmaes", **cell.options())
        base = base_operator(cfg)
        shipped = trained_policy(cell, algo="cmaes")
        assert isinstance(base, LinearOperator) and base.path == shipped.path
        obs = _obs()
        # the closed form of the linear operator: clip(pd(obs) + W obs_local + b)
        expected = np.clip(shipped.base(obs) + obs[:, : OBS.LOCAL_SIZE] @ shipped.weights.T + shipped.bias, -1, 1)
        np.testing.assert_allclose(base(obs), expected, rtol=0, atol=1e-6)
        record = base_record(base)
        assert record["name"] == "cmaes" and record["file"] == shipped.path.name
        assert record["base"] == base_record(shipped.base)
        np.testing.assert_array_equal(base_policy(record)(obs), base(obs))  # bit for bit from the record
        np.testing.assert_array_equal(
            base_policy(record)(obs), linear_actions(shipped.weights, shipped.bias, obs, shipped.base)
        )


def test_a_cell_without_a_shipped_cmaes_operator_is_refused_by_name():
    from baselines.training.records import base_operator

    with pytest.raises(FileNotFoundError, match=r"no shipped cmaes operator for alpha=0.3 .*train --algo cmaes"):
        base_operator(TrainConfig(algo="sac", alpha=0.3, base="cmaes"))
    with pytest.raises(ValueError, match="base must be one of"):
        TrainConfig(algo="sac", base="linear")
    with pytest.raises(ValueError, match="algo 'cmaes' learns a correction of the PD operator"):
        TrainConfig(algo="cmaes", base="cmaes")
    for bad in ({"name": "cmaes"}, {"name": "cmaes", "weights": [[0.0]], "bias": [0, 0], "base": None}):
        with pytest.raises(ValueError, match="weights"):
            base_policy(bad)


@pytest.mark.train
def test_a_residual_on_cmaes_starts_as_it_and_its_file_needs_nothing_shipped(tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3")
    from baselines.policies.trained import operator_actions
    from baselines.training.records import base_operator
    from baselines.training.run import _build_model, _zero_action_mean, make_training_env, train

    cfg = TrainConfig(algo="sac", alpha=0.05, base="cmaes", timesteps=64, seed=0, n_envs=2, env_kwargs=SHORT)
    env = make_training_env(cfg)
    try:
        model = _build_model(cfg, env)
        _zero_action_mean(model, cfg.log_std_init)
    finally:
        env.close()
    base = base_operator(cfg)
    obs = _obs()
    np.testing.assert_array_equal(operator_actions(model, obs, base), base(obs))  # starts as CMA-ES
    result = train(
        "sac", alpha=0.05, base="cmaes", timesteps=64, seed=0, n_envs=2, eval_episodes=1, n_evals=1,
        out=tmp_path / "run", progress=False, normalize_obs=False, **SHORT,
    )  # fmt: skip
    assert result["base"] == base_record(base)
    empty = tmp_path / "no_models"
    empty.mkdir()
    monkeypatch.setattr(trained_mod, "MODELS_DIR", empty)  # nothing shipped: the file is self-contained
    policy = trained_policy(path=result["files"]["model"])
    np.testing.assert_array_equal(policy.base(obs), base(obs))
    np.testing.assert_array_equal(policy(obs), operator_actions(policy.model, obs, base))
