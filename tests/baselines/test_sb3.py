"""baselines.training (through the documented baselines.sb3 entry points): training end to end
(PPO, SAC, shared-parameter multi-operator), the SB3 VecEnv adapters against the envs they wrap,
determinism, loading, and the shipped operators."""

import csv
import hashlib
import json
import shlex
import zipfile
from pathlib import Path

import gymnasium
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from sb3_settings import RAW_OBS, SHORT, TINY_PPO, check_policy  # noqa: E402

import consensus_env  # noqa: E402
from baselines import sb3  # noqa: E402
from baselines.policies.scripted import PDPolicy  # noqa: E402
from baselines.training import run as training_run  # noqa: E402
from consensus_env.envs import GYM_ID  # noqa: E402

pytestmark = pytest.mark.train
VERSION = GYM_ID.rsplit("-", 1)[-1]  # the env version the runs train on, as in their names


def _read_curve(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return rows


def _check_run(result, tmp_path, timesteps):
    out = tmp_path
    for name in ("model.zip", "learning_curve.csv", "learning_curve.png", "settings.json"):
        assert (out / name).is_file(), name
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")], "temporary files left behind"
    rows = _read_curve(out / "learning_curve.csv")
    assert list(rows[0]) == list(sb3.CSV_COLUMNS)
    t = [int(r["timesteps"]) for r in rows]
    assert t[0] == 0 and all(b > a for a, b in zip(t, t[1:])), t
    assert t[-1] == result["timesteps_done"] >= timesteps
    assert all(np.isfinite(float(r[c])) for r in rows for c in sb3.CSV_COLUMNS if c != "train_return")
    assert np.isfinite(float(rows[-1]["train_return"]))  # episodes of 20 steps have ended by then
    assert (out / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    settings = json.loads((out / "settings.json").read_text())
    assert settings["run_name"] == result["run_name"]
    assert settings["eval_seeds"] == result["eval_seeds"]
    assert min(settings["eval_seeds"]) >= sb3.EVAL_SEED
    with zipfile.ZipFile(out / "model.zip") as zf:
        meta = json.loads(zf.read(sb3.METADATA_MEMBER))
    assert meta["config"] == settings["config"]
    return rows


@pytest.mark.parametrize("normalize_obs", [False, True])
def test_ppo_end_to_end(tmp_path, normalize_obs):
    result = sb3.train("ppo", alpha=0.05, timesteps=256, seed=3, out=tmp_path, normalize_obs=normalize_obs, **TINY_PPO)
    assert result["run_name"] == f"Operator-{VERSION}__ppo__dynamic__alpha0.05__seed3"
    _check_run(result, tmp_path, 256)
    policy = sb3.trained_policy(path=tmp_path / "model.zip")
    assert ("obs_normalization" in policy.metadata) == normalize_obs
    check_policy(policy)
    # the reloaded policy is the trained one (with its observation statistics): its evaluation
    # reproduces the last row of the learning curve
    again = sb3.evaluate(
        policy, seeds=result["eval_seeds"], **sb3.TrainConfig(alpha=0.05, env_kwargs=SHORT).env_options()
    )
    assert again["mean_return"] == pytest.approx(result["final_eval"]["mean_return"], rel=1e-9)
    assert again["mean_effort_l2"] == pytest.approx(result["final_eval"]["mean_effort_l2"], rel=1e-9)


def test_sac_end_to_end(tmp_path):
    result = sb3.train(
        "sac",
        alpha=0.05,
        timesteps=300,
        seed=4,
        out=tmp_path,
        n_envs=1,
        batch_size=64,
        eval_episodes=1,
        n_evals=2,
        progress=True,
        **SHORT,
    )
    rows = _check_run(result, tmp_path, 300)
    assert len(rows) >= 2
    policy = sb3.trained_policy(path=tmp_path / "model.zip")
    assert type(policy.model).__name__ == "SAC"
    check_policy(policy)


def test_same_seed_same_learning_curve(tmp_path):
    curves = []
    for run, seed in (("a", 5), ("b", 5), ("c", 6)):
        sb3.train("ppo", alpha=0.05, timesteps=256, seed=seed, out=tmp_path / run, **TINY_PPO)
        curves.append((tmp_path / run / "learning_curve.csv").read_bytes())
    assert curves[0] == curves[1]
    assert curves[0] != curves[2]  # the seed matters


def test_init_warm_starts_from_a_model(tmp_path):
    """--init carries the weights: the warm-started run's first evaluation (before any update)
    is the init model's final evaluation, bit for bit; training then changes the policy, and the
    same warm start twice gives the same curve."""
    base = sb3.train("ppo", alpha=0.05, timesteps=128, seed=3, out=tmp_path / "base", **TINY_PPO, **RAW_OBS)
    init = tmp_path / "base" / "model.zip"
    runs = [
        sb3.train(
            "ppo",
            alpha=0.05,
            timesteps=256,
            seed=4,
            out=tmp_path / run,
            init=init,
            learning_rate=1e-3,
            lr_schedule="constant",
            **TINY_PPO,
            **RAW_OBS,
        )
        for run in ("a", "b")
    ]
    first = runs[0]["curve"][0]
    for key in ("mean_return", "mean_effort_l2", "mean_final_distance"):
        assert first[key] == base["final_eval"][key]
    assert runs[0]["final_eval"]["mean_return"] != first["mean_return"]  # it trained
    assert (tmp_path / "a" / "learning_curve.csv").read_bytes() == (tmp_path / "b" / "learning_curve.csv").read_bytes()
    settings = json.loads((tmp_path / "a" / "settings.json").read_text())
    assert settings["init_sha256"] == hashlib.sha256(init.read_bytes()).hexdigest()
    assert settings["config"]["init"] == str(init)


def test_init_applies_this_runs_settings(tmp_path):
    """A warm start keeps the file's network but trains with this run's settings."""
    sb3.train("ppo", alpha=0.05, timesteps=128, seed=3, out=tmp_path / "ppo", **TINY_PPO, **RAW_OBS)
    cfg = sb3.TrainConfig(
        alpha=0.05,
        timesteps=600,
        seed=9,
        n_envs=2,
        n_steps=32,
        batch_size=16,
        gamma=0.9,
        gae_lambda=0.8,
        learning_rate=2e-3,
        lr_schedule="constant",
        init=str(tmp_path / "ppo" / "model.zip"),
        **RAW_OBS,
    )
    env = sb3.make_vec_env(2, alpha=0.05, **SHORT)
    model = training_run._load_init(cfg, env, training_run._init_bytes(cfg))
    assert (model.n_steps, model.batch_size, model.gamma, model.gae_lambda, model.seed) == (32, 16, 0.9, 0.8, 9)
    assert model.lr_schedule(1.0) == model.lr_schedule(0.0) == 2e-3
    assert model.rollout_buffer.buffer_size == 32
    sb3.train(
        "sac",
        alpha=0.05,
        timesteps=64,
        seed=0,
        out=tmp_path / "sac",
        n_envs=1,
        batch_size=32,
        eval_episodes=1,
        n_evals=1,
        progress=False,
        **SHORT,
        **RAW_OBS,
    )
    cfg = sb3.TrainConfig(
        algo="sac",
        alpha=0.05,
        timesteps=700,
        seed=2,
        n_envs=1,
        batch_size=40,
        init=str(tmp_path / "sac" / "model.zip"),
        **RAW_OBS,
    )
    model = training_run._load_init(cfg, sb3.make_vec_env(1, alpha=0.05, **SHORT), training_run._init_bytes(cfg))
    assert (model.buffer_size, model.learning_starts, model.batch_size) == (700, 70, 40)
    assert model.replay_buffer.buffer_size == 700


def test_init_errors(tmp_path):
    def train(init, name, algo="ppo", **kw):
        extra = (
            dict(n_envs=1, batch_size=32, eval_episodes=1, n_evals=1, progress=False, **SHORT, **RAW_OBS)
            if algo == "sac"
            else {**TINY_PPO, **RAW_OBS}
        )
        sb3.train(algo, alpha=0.05, timesteps=64, seed=0, out=tmp_path / name, init=init, **{**extra, **kw})

    with pytest.raises(FileNotFoundError, match="init"):
        train(tmp_path / "none.zip", "x")
    with pytest.raises(FileNotFoundError, match="init"):
        train(tmp_path, "x")  # a directory
    (tmp_path / "text.zip").write_text("not a zip")
    with pytest.raises(ValueError, match="init: .* is not an SB3 model zip"):
        train(tmp_path / "text.zip", "x")
    with zipfile.ZipFile(tmp_path / "other.zip", "w") as zf:
        zf.writestr("readme.txt", "hello")
    with pytest.raises(ValueError, match=r"init: .* \(no 'data'"):
        train(tmp_path / "other.zip", "x")
    assert not (tmp_path / "x").exists()  # checked before anything is written
    sb3.train(
        "sac",
        alpha=0.05,
        timesteps=64,
        seed=0,
        out=tmp_path / "sac",
        n_envs=1,
        batch_size=32,
        eval_episodes=1,
        n_evals=1,
        progress=False,
        **SHORT,
        **RAW_OBS,
    )
    sac = tmp_path / "sac" / "model.zip"
    with pytest.raises(ValueError, match="sac model"):
        train(sac, "y")
    # without our metadata member the algorithm is read from SB3's own record
    with zipfile.ZipFile(sac) as src, zipfile.ZipFile(tmp_path / "bare.zip", "w") as dst:
        for name in src.namelist():
            if name != sb3.METADATA_MEMBER:
                dst.writestr(name, src.read(name))
    with pytest.raises(ValueError, match="sac model"):
        train(tmp_path / "bare.zip", "y")
    with pytest.raises(ValueError, match="normalize_obs"):
        train(sac, "z", algo="sac", normalize_obs=True)
    with pytest.raises(ValueError, match="net_arch"):
        train(sac, "z", algo="sac", net_arch=(32, 32))
    with pytest.raises(ValueError, match="gSDE"):
        train(sac, "z", algo="sac", sde_sample_freq=4)
    assert not (tmp_path / "y").exists() and not (tmp_path / "z").exists()
    with pytest.raises(ValueError, match="init"):
        sb3.TrainConfig(alpha=0.05, init=3)


def test_invalid_algo_and_settings_raise(tmp_path):
    with pytest.raises(ValueError, match="dqn"):
        sb3.train("dqn", alpha=0.05, timesteps=10, seed=0, out=tmp_path)
    with pytest.raises(ValueError, match="overlap"):
        sb3.train("ppo", alpha=0.05, timesteps=10, seed=9_999, out=tmp_path, n_envs=2)
    with pytest.raises(ValueError, match="not_an_option"):
        sb3.train("ppo", alpha=0.05, timesteps=10, seed=0, out=tmp_path / "run", not_an_option=1)
    assert not (tmp_path / "run").exists()  # nothing written for an invalid run
    with pytest.raises(ValueError, match="dqn"):
        sb3.trained_policy(alpha=0.05, algo="dqn")


def test_missing_shipped_model_names_alpha(tmp_path):
    with pytest.raises(FileNotFoundError, match="alpha=123"):
        sb3.trained_policy(alpha=123.0)
    with pytest.raises(FileNotFoundError):
        sb3.trained_policy(path=tmp_path / "nothing.zip")


def test_gym_vec_env_matches_single_envs():
    """Slot i of the SB3 adapter is Operator-v0 reset with seed + i; episodes end and restart."""
    kwargs = dict(alpha=0.05, duration=0.5, target="random")  # 10 steps, seed-dependent targets
    venv = sb3.make_vec_env(2, **kwargs)
    venv.seed(40)
    obs = venv.reset()
    envs = [gymnasium.make(sb3.ENV_ID, **kwargs) for _ in range(2)]
    ref = [e.reset(seed=40 + i)[0] for i, e in enumerate(envs)]
    np.testing.assert_array_equal(obs, np.stack(ref))
    rng = np.random.default_rng(1)
    total = np.zeros(2)
    for t in range(10):
        act = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
        obs, rew, dones, infos = venv.step(act)
        steps = [e.step(act[i]) for i, e in enumerate(envs)]
        np.testing.assert_allclose(rew, [s[1] for s in steps], rtol=1e-6)
        total += [s[1] for s in steps]
        if t < 9:
            assert not dones.any()
            np.testing.assert_array_equal(obs, np.stack([s[0] for s in steps]))
    assert dones.all()
    for i in range(2):
        np.testing.assert_array_equal(infos[i]["terminal_observation"], steps[i][0])
        assert infos[i]["TimeLimit.truncated"] is True
        assert infos[i]["episode"]["l"] == 10
        assert infos[i]["episode"]["r"] == pytest.approx(total[i], rel=1e-6)
    assert obs[0, 8] == 0.0  # restarted: elapsed fraction back to 0
    venv.close()


def test_parallel_vec_env_slots_and_resets():
    """Slot m*A + i is agent i of copy m (seeded seed + m*A); copies reset when their episode ends."""
    ops = {"operator_0": 0, "operator_3": 3}
    kwargs = dict(alpha=0.05, duration=0.5, target="random")
    venv = sb3.make_shared_vec_env(ops, 2, **kwargs)
    assert venv.num_envs == 4
    venv.seed(7)
    obs = venv.reset()
    refs = [consensus_env.parallel_env(operators=ops, **kwargs) for _ in range(2)]
    first = [r.reset(seed=7 + 2 * m)[0] for m, r in enumerate(refs)]
    np.testing.assert_array_equal(obs, np.stack([first[m][a] for m in range(2) for a in ops]))
    assert not np.array_equal(obs[0], obs[2])  # the copies differ (their targets do)
    rng = np.random.default_rng(2)
    for _t in range(10):
        act = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        obs, rew, dones, infos = venv.step(act)
        steps = [r.step({a: act[2 * m + i] for i, a in enumerate(ops)}) for m, r in enumerate(refs)]
        np.testing.assert_allclose(rew, [steps[m][1][a] for m in range(2) for a in ops], rtol=1e-6)
    assert dones.all()
    for m in range(2):
        for i, a in enumerate(ops):
            np.testing.assert_array_equal(infos[2 * m + i]["terminal_observation"], steps[m][0][a])
            assert infos[2 * m + i]["episode"]["l"] == 10
    assert np.all(obs[:, 8] == 0.0)
    venv.close()


def test_train_shared_smoke(tmp_path):
    ops = {"operator_0": 0, "operator_3": 3}
    result = sb3.train_shared(
        "ppo",
        operators=ops,
        alpha=0.05,
        timesteps=300,
        seed=0,
        out=tmp_path,
        n_envs=2,
        n_steps=32,
        batch_size=64,
        eval_episodes=1,
        n_evals=1,
        progress=False,
        **SHORT,
    )
    assert result["run_name"].startswith(f"OperatorParallel-{VERSION}-2ops__ppo")
    _check_run(result, tmp_path, 300)
    check_policy(sb3.trained_policy(path=tmp_path / "model.zip"))


def test_evaluate_matches_single_env():
    """The batched evaluation equals episode-by-episode rollouts of the Gymnasium env."""
    kwargs = dict(alpha=0.05, duration=0.5, target="random")
    env = gymnasium.make(sb3.ENV_ID, **kwargs)
    pd = PDPolicy.for_env(env)
    got = sb3.evaluate(pd, seeds=[11, 12], **kwargs)
    rets, dist = [], []
    for s in (11, 12):
        obs, _ = env.reset(seed=s)
        ret, done = 0.0, False
        while not done:
            obs, r, term, trunc, info = env.step(pd(obs))
            ret += r
            done = term or trunc
        rets.append(ret)
        dist.append(info["distance"])
    assert got["returns"] == pytest.approx(rets, rel=1e-12)
    assert got["mean_final_distance"] == pytest.approx(np.mean(dist), rel=1e-12)
    assert got["std_return"] > 0  # random targets: the seeds differ


def test_cli_train(tmp_path, capsys):
    from consensus_env.cli import main

    out = tmp_path / "run"
    rc = main(
        [
            "train",
            "--algo",
            "ppo",
            "--alpha",
            "10",
            "--timesteps",
            "64",
            "--seed",
            "2",
            "--out",
            str(out),
            "--n-envs",
            "2",
            "--n-steps",
            "32",
            "--batch-size",
            "64",
            "--eval-episodes",
            "1",
            "--n-evals",
            "1",
            "--no-progress",
        ]
    )
    assert rc == 0
    assert (out / "model.zip").is_file()
    settings = json.loads((out / "settings.json").read_text())
    assert settings["command"].startswith("consensus-env train --algo ppo --alpha 10 --timesteps 64 --seed 2")
    assert "held-out seeds" in capsys.readouterr().out


@pytest.mark.parametrize(
    "cfg",
    [
        sb3.TrainConfig(algo="ppo", alpha=0.05, timesteps=400_000, seed=1),
        sb3.TrainConfig(
            algo="sac",
            alpha=0.0,
            controller="kinematic",
            KI=10.0,
            timesteps=1000,
            seed=3,
            n_envs=1,
            learning_rate=1e-3,
            lr_schedule="constant",
            gamma=0.99,
            gae_lambda=0.9,
            net_arch=(32,),
            log_std_init=-3.0,
            n_steps=64,
            batch_size=32,
            normalize_obs=True,
            normalize_reward=False,
            sde_sample_freq=4,
            eval_episodes=2,
            eval_seed=20_000,
            n_evals=3,
            env_kwargs={"target": (2.5, 1.0), "w_effort": 0.002},
        ),
        sb3.TrainConfig(
            alpha=1.0,
            timesteps=500,
            seed=0,
            operators={"operator_0": 0, "operator_2": 2},
            n_envs=2,
            env_kwargs={"target": "random"},
        ),
        sb3.TrainConfig(
            alpha=0.05,
            timesteps=1000,
            seed=2,
            learning_rate=1e-4,
            init="runs/base/model.zip",
            env_kwargs={"w_effort": 0.004},
        ),
        sb3.TrainConfig(alpha=0.05, timesteps=1000, seed=2, init="my runs/it's/model.zip"),
        sb3.TrainConfig(alpha=0.05, timesteps=1000, seed=2, env_kwargs={"plant": "analytic"}),
    ],
)
def test_recorded_command_reproduces_the_config(cfg):
    """settings.json's command, parsed by the CLI, gives back the same TrainConfig."""
    from consensus_env.cli import build_parser

    argv = shlex.split(cfg.command("out dir/x"))
    assert argv[0] == "consensus-env"
    args = build_parser().parse_args(argv[1:])
    assert args.out == "out dir/x"
    assert sb3.config_from_args(args) == cfg


def test_command_is_none_for_options_the_cli_lacks():
    assert sb3.TrainConfig(alpha=0.05, env_kwargs={"duration": 2.0}).command("x") is None


# --- the retired fixed-target operators ------------------------------------------------------------------
FIXED_TARGET_ALPHAS = (10.0, 0.05, 0.0)


def _fixed_target(alpha: float):
    from baselines.policies.trained import FIXED_TARGET_DIR

    return FIXED_TARGET_DIR / sb3.shipped_name("ppo", "dynamic", alpha)


@pytest.mark.parametrize("alpha", FIXED_TARGET_ALPHAS)
def test_fixed_target_operator_small_loads_and_acts_and_is_not_a_cells_model(alpha):
    path = _fixed_target(alpha)
    assert path.is_file() and path.stat().st_size < sb3.MAX_MODEL_BYTES
    from baselines.policies.trained import read_metadata

    meta = read_metadata(path)
    assert meta["config"]["algo"] == "ppo" and meta["config"]["alpha"] == alpha
    assert meta["command"].startswith(f"consensus-env train --algo ppo --alpha {alpha:g} ")
    assert "target" not in meta["config"]["env_kwargs"]  # trained when the fixed target was the default
    # retired: trained_policy(algo="ppo") never finds it
    for info in sb3.shipped_models().values():
        assert Path(info["path"]).parent == sb3.MODELS_DIR
    policy = sb3.trained_policy(path=path)
    check_policy(policy)
    env = gymnasium.make(sb3.ENV_ID, alpha=alpha)
    obs, _ = env.reset(seed=sb3.EVAL_SEED)
    assert env.action_space.contains(policy(obs))


@pytest.mark.slow
def test_fixed_target_ppo_beats_pd_at_alpha_005_on_its_target():
    """On the paper's fixed target it was trained for, the retired alpha = 0.05 operator earns a
    higher mean return than the paper's PD operator over 10 held-out seeds, with less effort,
    and closes most of the gap the network leaves without an operator."""
    seeds = range(sb3.EVAL_SEED, sb3.EVAL_SEED + 10)
    env = gymnasium.make(sb3.ENV_ID, alpha=0.05)
    ppo = sb3.evaluate(sb3.trained_policy(path=_fixed_target(0.05)), seeds=seeds, alpha=0.05)
    pd = sb3.evaluate(PDPolicy.for_env(env), seeds=seeds, alpha=0.05)
    zero = sb3.evaluate(lambda obs: np.zeros((len(obs), 2), dtype=np.float32), seeds=seeds, alpha=0.05)
    assert ppo["episodes"] == pd["episodes"] == 10
    assert ppo["mean_return"] > pd["mean_return"]
    assert ppo["mean_effort_l2"] < pd["mean_effort_l2"]
    assert ppo["mean_final_distance"] < 0.2 * zero["mean_final_distance"]
