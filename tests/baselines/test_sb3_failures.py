"""baselines.training's SB3 adapters when a world fails: per-world resets, termination, the failure
price kept whole under reward normalisation; training's file handling and throughput."""

import zipfile

import gymnasium
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from sb3_settings import TINY_PPO  # noqa: E402

from baselines import sb3  # noqa: E402
from baselines.policies.trained import FIXED_TARGET_DIR  # noqa: E402
from baselines.training import run as training_run  # noqa: E402
from consensus_env.envs import GYM_ID  # noqa: E402

pytestmark = pytest.mark.train


# --- failures: per-world resets, termination, the price kept whole --------------------------------------
FAILING = dict(alpha=0.05, engage_time=0.5, duration=0.5, max_force=1e5)  # a full push diverges at once


def test_gym_vec_env_resets_only_the_world_that_failed():
    """World 1 fails at its third step: it alone ends (terminated, so SB3 does not bootstrap) and
    restarts, with its terminal observation and info from the ended episode; worlds 0 and 2 go
    on to the time limit, their episodes 10 steps long, step for step those of single envs."""
    venv = sb3.make_vec_env(3, **FAILING)
    venv.seed(30)
    obs = venv.reset()
    singles = [gymnasium.make(GYM_ID, **FAILING) for _ in range(3)]
    for i, e in enumerate(singles):
        np.testing.assert_array_equal(obs[i], e.reset(seed=30 + i)[0])
    for t in range(10):
        act = np.zeros((3, 2), dtype=np.float32)
        if t == 2:
            act[1] = 1.0
        obs, rew, dones, infos = venv.step(act)
        steps = {}
        for i in (0, 2) if t > 2 else (0, 1, 2):
            steps[i] = singles[i].step(act[i])
            o, r, term, trunc, _ = steps[i]
            assert rew[i] == pytest.approx(r, rel=1e-6)
            assert dones[i] == (term or trunc)
            if not dones[i]:
                np.testing.assert_array_equal(obs[i], o)
        if t == 2:
            o, r, term, trunc, info = steps[1]
            assert term and not trunc and dones.tolist() == [False, True, False]
            np.testing.assert_array_equal(infos[1]["terminal_observation"], o)
            assert infos[1]["TimeLimit.truncated"] is False and infos[1]["failed"] is True
            assert infos[1]["episode"]["l"] == 3 and infos[1]["episode"]["r"] == pytest.approx(info["return"], rel=1e-6)
            assert rew[1] == pytest.approx(r, rel=1e-6) and r < -1e6  # the lump failure price
            assert obs[1, 8] == 0.0  # world 1 restarted in the same step
        elif t < 9:
            assert not dones.any()
    assert dones.tolist() == [True, False, True]  # world 1's second episode is 7 steps old
    for i in (0, 2):
        assert infos[i]["episode"]["l"] == 10 and infos[i]["TimeLimit.truncated"] is True
    venv.close()


def test_gym_vec_env_needs_same_step_autoreset():
    from baselines.training.adapters import GymVectorVecEnv

    venv = gymnasium.make_vec(GYM_ID, num_envs=2, vectorization_mode="vector_entry_point", duration=0.5)
    with pytest.raises(ValueError, match="SAME_STEP"):
        GymVectorVecEnv(venv)


def test_parallel_vec_env_failure_is_terminal():
    venv = sb3.make_shared_vec_env({"operator_0": 0, "operator_3": 3}, 1, **FAILING)
    venv.seed(3)
    venv.reset()
    dones = np.zeros(2, dtype=bool)
    while not dones.any():
        _, _, dones, infos = venv.step(np.ones((2, 2), dtype=np.float32))
    assert dones.all()
    assert all(i["TimeLimit.truncated"] is False and i["failed"] is True for i in infos)
    venv.close()


def test_reward_normalisation_keeps_a_lump_price_whole():
    """The training stack (adapter + VecNormalize) scales a failure's lump reward like any other
    and clips nothing: the learner sees raw / sqrt(var + eps) of the running return statistics,
    here far beyond SB3's default clip of 10."""
    cfg = sb3.TrainConfig(
        alpha=0.05, timesteps=1000, seed=0, n_envs=2, env_kwargs=dict(engage_time=0.5, duration=5.0, max_force=1e5)
    )
    env = training_run.make_training_env(cfg)
    assert env.clip_reward == np.inf
    env.reset()
    for t in range(91):
        act = np.zeros((2, 2), dtype=np.float32)
        if t == 90:
            act[1] = 1.0
        _, rew, dones, _ = env.step(act)
    raw = env.get_original_reward()
    assert dones.tolist() == [False, True] and raw[1] < -1e6
    scaled = raw / np.sqrt(env.ret_rms.var + env.epsilon)
    assert abs(scaled[1]) > 10  # what the default clip would have cut
    np.testing.assert_allclose(rew, scaled, rtol=1e-6)
    env.close()


def test_cli_train_out_that_is_a_file_is_one_line(tmp_path, capsys):
    from consensus_env.cli import main

    f = tmp_path / "taken"
    f.write_text("x")
    rc = main(["train", "--alpha", "10", "--timesteps", "64", "--seed", "2", "--out", str(f), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "existing file" in err and f.read_text() == "x"


def test_train_removes_stale_temporaries_and_takes_the_plant(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    stale = out / ".model.zip.dead.tmp"
    stale.write_bytes(b"half")
    result = sb3.train(
        "ppo",
        alpha=0.05,
        timesteps=64,
        seed=3,
        out=out,
        plant="pymunk",
        **{**TINY_PPO, "n_evals": 1, "eval_episodes": 1},
    )
    assert not stale.exists()
    assert result["config"]["env_kwargs"]["plant"] == "pymunk"


def test_init_with_a_zip_that_is_not_a_model_names_it(tmp_path, capsys):
    from consensus_env.cli import main

    bad = tmp_path / "photos.zip"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("a.txt", "a")
    rc = main(
        [
            "train",
            "--alpha",
            "10",
            "--timesteps",
            "64",
            "--seed",
            "2",
            "--out",
            str(tmp_path / "r"),
            "--init",
            str(bad),
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and str(bad) in err and "not an SB3 model" in err
    assert not (tmp_path / "r").exists()


def test_training_throughput_compares_against_a_zero_cost_env():
    """The zero-cost env has the operator env's spaces, pays nothing per step, and ends episodes
    at the time limit; the throughput rows are measured, not asserted (a ratio is printed)."""
    from baselines.training.adapters import make_vec_env
    from baselines.training.throughput import ZeroCostVecEnv, training_throughput

    env = make_vec_env(2, engage_time=0.5)
    zero = ZeroCostVecEnv(2, env.observation_space, env.action_space, episode_steps=3)
    obs = zero.reset()
    assert obs.shape == (2,) + env.observation_space.shape
    for _ in range(2):
        _, r, done, _ = zero.step(np.zeros((2, 2)))
        assert not done.any() and not r.any()
    _, _, done, infos = zero.step(np.zeros((2, 2)))
    assert done.all() and infos[0]["TimeLimit.truncated"] and "terminal_observation" in infos[0]
    env.close()
    (row,) = training_throughput(plant="pymunk", rollouts=1, settings=((2, 16, 16),), engage_time=0.5)
    assert row["env_steps_per_s"] > 0 and row["zero_cost_steps_per_s"] > 0
    assert row["ratio"] == pytest.approx(row["env_steps_per_s"] / row["zero_cost_steps_per_s"])


def test_trained_policy_rows_do_not_depend_on_the_batch():
    """Each row of a batch gets the action its observation gets alone (bit for bit), so a vector
    env's world i scores as a single env with its seed."""
    policy = sb3.trained_policy(path=FIXED_TARGET_DIR / "ppo_dynamic_alpha10.zip")
    obs = np.random.default_rng(3).uniform(-1, 1, (7, 9)).astype(np.float32)
    batch = policy(obs)
    assert batch.shape == (7, 2) and batch.dtype == np.float32
    for row, action in zip(obs, batch):
        assert np.array_equal(policy(row), action)
    assert np.array_equal(policy(np.repeat(obs[:1], 5, axis=0)), np.repeat(batch[:1], 5, axis=0))
