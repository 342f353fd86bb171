"""The attacker with a tiny budget: its signals are the closed forms of the module doc, its
batched analytic episodes are the single env's bit for bit, a failure scores by its time, the
search is seeded and resumes exactly, and the worst signal replays from its pymunk recording."""

import json

import gymnasium
import numpy as np
import pytest

import consensus_env as ce
from baselines.experiments import attack as atk
from baselines.experiments import attack_search as search
from consensus_env.cli import main
from consensus_env.envs import GYM_ID
from consensus_env.envs.core import OBS
from consensus_env.recording import replay
from consensus_env.scenarios import PAPER_NOISE

pytest.importorskip("cma")
pytest.importorskip("minari")

TINY = dict(engage_time=1.0, duration=1.5, episodes=1, popsize=4, signal="both", segments=3)


def test_signals_are_their_closed_forms():
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, size=(5, 2, OBS.LOCAL_SIZE)).astype(np.float32)
    obs[..., OBS.ELAPSED] = rng.uniform(0, 1, size=(5, 2))
    for signal in atk.SIGNALS:
        segments = 1 if signal == "feedback" else 4
        p = rng.standard_normal(atk.SignalPolicy.size(2, segments, signal))
        pol = atk.SignalPolicy(p, 2, segments, signal)
        got = pol(obs)
        per = p.reshape(2, -1)
        for b in range(5):
            for a in range(2):
                o = obs[b, a].astype(np.float64)
                seg = min(int(o[OBS.ELAPSED] * segments), segments - 1)
                k = 2 * segments if signal != "feedback" else 2
                u = per[a, 2 * seg : 2 * seg + 2].copy() if signal != "feedback" else per[a, :2].copy()
                if signal != "open":
                    z = np.concatenate([o[OBS.OWN_POSITION], o[OBS.OWN_VELOCITY]])
                    u += per[a, k:].reshape(2, 4) @ z
                np.testing.assert_allclose(got[b, a], np.tanh(u).astype(np.float32), rtol=1e-6)
                assert np.array_equal(pol.agent(a)(obs[b, a]), got[b, a])
    with pytest.raises(ValueError, match="params"):
        atk.SignalPolicy(np.zeros(3), 1, 2, "open")


def test_batched_search_episodes_are_the_single_env_and_failures_score_by_time(tmp_path):
    """A full pull on the paper's controller at alpha = 1 folds the elbow: its score is
    -(1 - t_fail / duration) with the env's own failure time; the other candidates' least
    margins are the single analytic env's min_margin info bit for bit."""
    s = dict(
        config_fields={},
        alpha=1.0,
        controller="dynamic",
        KI=None,
        arms=[0],
        signal="open",
        segments=1,
        seeds=[7, 8],
        noise=list(PAPER_NOISE),
        engage_time=2.0,
        duration=8.0,
    )
    batch = search._Batch(s, popsize=3)
    pull = np.full(2, -4.0)  # tanh(-4) ~ -1: the full pull toward the base
    cands = [atk.SignalPolicy(p, 1, 1, "open") for p in (pull, np.zeros(2), np.array([0.3, -0.2]))]
    results = batch.run(cands)
    for pol, eps in zip(cands, results):
        for ep in eps:
            env = gymnasium.make(GYM_ID, robot=0, **search._env_kwargs(s, "analytic"))
            obs, info = env.reset(seed=ep["seed"])
            while True:
                obs, r, term, trunc, info = env.step(pol.agent(0)(obs))
                if term or trunc:
                    break
            assert ep["failed"] == info["failed"] and ep["status"] == info["status"]
            assert ep["min_margin"] == info["min_margin"] and ep["time"] == info["time"]
            assert ep["failure"] == info["failure"]
    assert all(ep["failed"] for ep in results[0]), "the full pull must break the paper's loop"
    for ep in results[0]:
        assert ep["score"] == pytest.approx(-(1 - ep["time"] / s["duration"]))
        assert ep["min_margin"] == 0.0
    assert all(not ep["failed"] and ep["score"] == ep["min_margin"] > 0 for ep in results[1])


def test_seeded_resumable_and_the_worst_replays(tmp_path):
    kw = dict(config="robust", alpha=1.0, arms=(0,), seed=3, **TINY)
    full = atk.attack(generations=2, out_dir=tmp_path / "full", **kw)
    atk.attack(generations=1, out_dir=tmp_path / "resumed", confirm=False, **kw)
    # The same fields given as a mapping are the same attack: it resumes, and is named by them.
    resumed = atk.attack(generations=2, out_dir=tmp_path / "resumed", **{**kw, "config": dict(ce.ROBUST)})
    assert resumed["settings"]["config"] == "robust"
    strip = lambda h: [{k: v for k, v in g.items() if k != "wall"} for g in h]  # noqa: E731
    assert strip(full["history"]) == strip(resumed["history"]) and len(full["history"]) == 2
    assert full["worst"]["params"] == resumed["worst"]["params"]
    best = min(g["best"] for g in full["history"])
    assert full["worst"]["score"] == best
    assert replay(tmp_path / "full" / "worst", check=True).ok
    data = json.loads((tmp_path / "full" / "report.json").read_text())
    assert data["worst"]["score"] == best and len(data["pymunk"]) == 1
    assert "consensus-env replay" in (tmp_path / "full" / "report.md").read_text()
    with pytest.raises(ValueError, match="another attack"):
        atk.attack(generations=2, out_dir=tmp_path / "full", **{**kw, "alpha": 10.0})
    with pytest.raises(ValueError, match="another attack"):
        atk.attack(generations=2, out_dir=tmp_path / "full", **{**kw, "config": dict(ce.ROBUST, torque_limit=400.0)})


def test_cli_two_arms_from_a_relative_out_dir(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["attack", "--config", "paper", "--alpha", "1", "--arms", "0,3", "--signal", "feedback"]
    argv += ["--generations", "1", "--popsize", "3", "--episodes", "1", "--engage-time", "1", "--duration", "1"]
    assert main([*argv, "--out", "atk"]) == 0
    assert "Replay: `consensus-env replay atk/worst --check`" in capsys.readouterr().out
    assert main(["replay", "atk/worst", "--check"]) == 0
    assert main([*argv[:6], "0,0", *argv[7:], "--out", "x"]) == 2
    assert "arms" in capsys.readouterr().err
    assert main([*argv, "--config", "nowhere.json", "--out", "y"]) == 2


def test_a_signal_that_breaks_the_paper_does_not_break_robust(tmp_path):
    """A short seeded search on the paper's configuration at alpha = 1 finds a failure, and
    pymunk confirms it; the same signal replayed under ROBUST, its torques counted against
    TABLE_I_TORQUE_LIMIT, keeps the loop up on both plants."""
    from consensus_env.scenarios import ROBUST, TABLE_I_TORQUE_LIMIT

    kw = dict(alpha=1.0, arms=(0,), signal="open", segments=2, popsize=4, generations=1, episodes=1, sigma0=2.0)
    kw.update(engage_time=2.0, duration=8.0, seed=0)
    paper = atk.attack(config="paper", out_dir=tmp_path / "paper", **kw)
    worst = paper["worst"]
    assert worst["score"] < 0 and all(ep["failed"] for ep in worst["episodes"])
    assert all(ep["failed"] for ep in paper["pymunk"])
    s = {**paper["settings"], "config_fields": dict(ROBUST, torque_limit=TABLE_I_TORQUE_LIMIT)}
    pol = atk.SignalPolicy(worst["params"], 1, s["segments"], s["signal"])
    (analytic,) = search._Batch(s, popsize=1).run([pol])
    assert not any(ep["failed"] for ep in analytic) and all(ep["min_margin"] > 0 for ep in analytic)
    assert not any(ep["failed"] for ep in search._confirm(s, worst["params"], tmp_path / "robust"))
    assert replay(tmp_path / "robust", check=True).ok


def test_network_presets_are_attacked_as_the_env_runs_them(tmp_path, monkeypatch, capsys):
    """``network="lossy"``: the batched episodes are the single env's on that preset bit for bit,
    the preset changes the run, and from the command line the worst signal's recording (lossy
    links included) replays."""
    base = dict(config_fields={}, alpha=1.0, controller="dynamic", KI=None, arms=[0], signal="open")
    base.update(segments=1, seeds=[5], noise=list(PAPER_NOISE), engage_time=1.0, duration=2.0)
    push = atk.SignalPolicy(np.array([0.6, -0.4]), 1, 1, "open")
    runs = {}
    for network in ("paper", "lossy"):
        s = dict(base, network=network)
        (ep,) = search._Batch(s, popsize=2).run([push])[0]
        env = gymnasium.make(GYM_ID, robot=0, **search._env_kwargs(s, "analytic"))
        obs, info = env.reset(seed=5)
        while True:
            obs, r, term, trunc, info = env.step(push.agent(0)(obs))
            if term or trunc:
                break
        assert ep["min_margin"] == info["min_margin"] and ep["status"] == info["status"]
        runs[network] = ep["min_margins"]
    assert runs["paper"] != runs["lossy"], "the preset must reach the batched loop"
    with pytest.raises(ValueError, match="network"):
        atk.attack(network="wired", generations=1, **TINY)
    monkeypatch.chdir(tmp_path)
    argv = ["attack", "--config", "robust", "--network", "lossy", "--generations", "1", "--popsize", "3"]
    argv += ["--episodes", "1", "--engage-time", "1", "--duration", "1", "--out", "lossy"]
    assert main(argv) == 0
    assert json.loads((tmp_path / "lossy" / "report.json").read_text())["settings"]["network"] == "lossy"
    assert main(["replay", "lossy/worst", "--check"]) == 0
