"""Human operator models (baselines.policies.human) against their closed forms: PD exactly at
zero delay and lag, the delay as a time shift, the lag's step response, the minimum-jerk
polynomial, noise whose standard deviation scales with the signal, and seeded reproducibility
through evaluate, recordings and the PettingZoo env."""

from __future__ import annotations

import math
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym
import numpy as np
import pytest

from baselines.experiments import benchmark
from baselines.experiments.evaluate import evaluate
from baselines.policies import registry
from baselines.policies.human import CrossoverOperator, DelayedPD, ImpedanceOperator
from baselines.policies.scripted import PDPolicy
from consensus_env.envs import GYM_ID
from consensus_env.envs.core import OBS, VEL_SCALE

FAST = dict(engage_time=0.5, duration=2.0)
DT = 0.05
N = 40  # agent steps of a synthetic episode
REACH, MAX_FORCE = 2.0, 40.0
EPS32 = 2.0**-23


def _model(cls, **params):
    return cls(reach=REACH, max_force=MAX_FORCE, dt=DT, **params)


def _obs(B, rng, e=None, v=None):
    """A synthetic episode of observations (N, B, 9): random own position and velocity (or the
    given constants), the elapsed fraction k / N."""
    obs = np.zeros((N, B, OBS.LOCAL_SIZE))
    obs[..., OBS.OWN_POSITION] = rng.uniform(-0.5, 0.5, (N, B, 2)) if e is None else np.asarray(e) / REACH
    obs[..., OBS.OWN_VELOCITY] = rng.uniform(-0.5, 0.5, (N, B, 2)) if v is None else np.asarray(v) / VEL_SCALE
    obs[..., OBS.ELAPSED] = (np.arange(N) / N)[:, None]
    return obs.astype(np.float32)


def _run(policy, obs, seeds=None):
    if seeds is not None:
        policy.reset(seeds)
    return np.stack([policy(o) for o in obs]).astype(np.float64) * MAX_FORCE  # forces (N)


def test_delayed_pd_without_delay_or_lag_is_pd_exactly_in_the_env():
    env = gym.make(GYM_ID, **FAST)
    pd = PDPolicy.for_env(env)
    human = registry.make_operator("delayed_pd", env, delay=0.0, lag=0.0)
    obs, _ = env.reset(seed=1)
    human.reset([1])
    done = False
    while not done:
        a = human(obs)
        np.testing.assert_array_equal(np.clip(a, -1.0, 1.0), pd(obs))
        obs, _, term, trunc, _ = env.step(a)
        done = term or trunc
    env.close()


@pytest.mark.parametrize("steps", [1, 4, 7])
def test_delay_is_a_time_shift_of_the_pd_force(steps):
    obs = _obs(3, np.random.default_rng(0))
    pd = PDPolicy(reach=REACH, max_force=MAX_FORCE)
    F = _run(_model(DelayedPD, delay=steps * DT, lag=0.0), obs, seeds=0)
    expected = np.zeros_like(F)
    expected[steps:] = [pd.force(o) for o in obs[:-steps]]
    np.testing.assert_array_equal(F, (expected / MAX_FORCE).astype(np.float32).astype(np.float64) * MAX_FORCE)


def test_a_fractional_delay_interpolates_linearly_between_steps():
    obs = _obs(2, np.random.default_rng(1))
    pd = PDPolicy(reach=REACH, max_force=MAX_FORCE)
    u = np.stack([pd.force(o) for o in obs])
    F = _run(_model(DelayedPD, delay=2.5 * DT, lag=0.0), obs, seeds=0)
    expected = np.zeros_like(F)
    expected[2] = 0.5 * u[0]
    expected[3:] = 0.5 * u[1:-2] + 0.5 * u[:-3]
    np.testing.assert_allclose(F, expected, rtol=0, atol=4 * EPS32 * np.abs(u).max())


@pytest.mark.parametrize("tau", [0.1, 0.37])
def test_the_lag_is_a_first_order_filter(tau):
    e = np.array([[0.3, -0.2]])
    obs = _obs(1, np.random.default_rng(2), e=e, v=np.zeros((1, 2)))
    F = _run(_model(DelayedPD, delay=0.0, lag=tau), obs, seeds=0)[:, 0]
    u = -30.0 * (obs[0, 0, OBS.OWN_POSITION].astype(np.float64) * REACH)
    t = (np.arange(N) + 1) * DT  # the state at the end of each held step
    expected = u[None] * (1.0 - np.exp(-t / tau))[:, None]
    np.testing.assert_allclose(F, expected, rtol=4 * EPS32, atol=1e-12)


def test_crossover_is_lead_lag_delay_on_the_error():
    """Without remnant: K_p (T_L s + 1) / (T_I s + 1) e^{-tau_e s} on -e, -x' is DelayedPD with
    kp = K_p, kd = K_p T_L, delay tau_e, lag T_I."""
    obs = _obs(2, np.random.default_rng(3))
    cross = _run(_model(CrossoverOperator, K_p=20.0, T_L=0.4, T_I=0.15, tau_e=0.25, rho=0.0), obs, seeds=0)
    pd = _run(_model(DelayedPD, kp=20.0, kd=20.0 * 0.4, delay=0.25, lag=0.15), obs, seeds=0)
    np.testing.assert_allclose(cross, pd, rtol=0, atol=8 * EPS32 * MAX_FORCE)


def test_minimum_jerk_reference_is_the_quintic():
    e0 = np.array([[0.8, -0.4]])
    T = 1.3
    obs = _obs(1, np.random.default_rng(4), e=np.zeros((1, 2)), v=np.zeros((1, 2)))
    obs[0, 0, OBS.OWN_POSITION] = e0 / REACH  # start offset; afterwards the arm sits at the target
    u = np.clip(np.arange(N) * DT / T, 0.0, 1.0)
    e0 = obs[0, 0, OBS.OWN_POSITION].astype(np.float64) * REACH
    spring = _run(_model(ImpedanceOperator, M=0.0, B=0.0, K=1.0, T=T, c=0.0), obs, seeds=0)[1:, 0]
    np.testing.assert_allclose(spring, (e0 * (1 - (10 * u**3 - 15 * u**4 + 6 * u**5))[:, None])[1:], atol=4 * EPS32)
    damper = _run(_model(ImpedanceOperator, M=0.0, B=1.0, K=0.0, T=T, c=0.0), obs, seeds=0)[:, 0]
    rate = -e0 * ((30 * u**2 - 60 * u**3 + 30 * u**4) / T)[:, None]
    np.testing.assert_allclose(damper, rate, atol=4 * EPS32)


def _noise_sd(model, e, worlds=4000):
    """The sample standard deviation, per unit of the noiseless force, of the force at step 1
    (the reference already at the target) over ``worlds`` worlds with their own seeds."""
    obs = _obs(worlds, np.random.default_rng(5), e=np.broadcast_to(e, (worlds, 2)), v=np.zeros((worlds, 2)))
    F = _run(model, obs[:2], seeds=list(range(worlds)))[1]
    F0 = -model.K * obs[1, 0, OBS.OWN_POSITION].astype(np.float64) * REACH
    return np.std((F - F0) / np.linalg.norm(F0), ddof=1), 2 * worlds


@pytest.mark.parametrize("scale", [1.0, 3.0])
def test_signal_dependent_noise_sd_is_proportional_to_the_force(scale):
    c = 0.05
    model = _model(ImpedanceOperator, M=0.0, B=0.0, K=100.0, T=DT, c=c)
    sd, n = _noise_sd(model, np.array([0.03, -0.04]) * scale)
    # the sample sd of n normals has relative standard error ~ 1 / sqrt(2 (n - 1)); 5 of them
    assert abs(sd / c - 1.0) < 5.0 / math.sqrt(2 * (n - 1))


def test_remnant_variance_is_a_fraction_of_the_signal_variance():
    rho, worlds = 0.04, 4000
    model = _model(CrossoverOperator, K_p=1.0, T_L=0.0, T_I=0.0, tau_e=0.0, rho=rho)
    for e in (0.05, 0.2):
        obs = _obs(worlds, np.random.default_rng(6), e=np.full((worlds, 2), e), v=np.zeros((worlds, 2)))
        F = _run(model, obs[:5], seeds=list(range(worlds)))[4]
        e32 = float(obs[0, 0, 0]) * REACH
        sd = np.std(F + e32, ddof=1) / abs(e32)
        n = 2 * worlds
        assert abs(sd / math.sqrt(rho) - 1.0) < 5.0 / math.sqrt(2 * (n - 1))


def test_bad_parameters_are_refused_by_name():
    with pytest.raises(ValueError, match="delay"):
        _model(DelayedPD, delay=-0.1)
    with pytest.raises(ValueError, match="T must"):
        _model(ImpedanceOperator, T=0.0)
    with pytest.raises(ValueError, match="unknown parameter"):
        _model(CrossoverOperator, gain=3.0)
    with pytest.raises(ValueError, match="seeds"):
        _model(DelayedPD).reset([-1])


@pytest.mark.parametrize("name", ["delayed_pd", "crossover", "impedance"])
def test_seeded_episodes_are_reproducible_and_independent_of_batching(name):
    a = evaluate(name, seeds=[0, 1, 2], num_envs=3, **FAST)
    b = evaluate(name, seeds=[0, 1, 2], num_envs=1, **FAST)
    assert a["per_episode"] == b["per_episode"]
    assert a["all_ok"]
    if name != "delayed_pd":  # noisy: seeds differ
        assert a["per_episode"][0]["effort_l2"] != a["per_episode"][1]["effort_l2"]


def test_the_clip_is_counted_by_the_env():
    r = evaluate("impedance", seeds=[0], **FAST)  # K = 135 N/m on a metre-sized offset: saturates
    assert r["per_episode"][0]["clipped"] > 0
    assert evaluate("delayed_pd", seeds=[0], max_force=1.0, **FAST)["per_episode"][0]["clipped"] > 0


def test_a_recorded_human_model_replays_exactly(tmp_path):
    live = evaluate("crossover", seeds=[3, 4], record=tmp_path / "rec", **FAST)
    replay = evaluate(f"recording:{tmp_path / 'rec'}", **FAST)
    assert replay["per_episode"] == live["per_episode"]


def test_several_human_operators_on_the_pettingzoo_env():
    ops = {"operator_0": 0, "operator_3": 3}
    a = evaluate("impedance", seeds=[0, 1], operators=ops, target="random", **FAST)
    b = evaluate("impedance", seeds=[0, 1], operators=ops, target="random", **FAST)
    assert a["per_episode"] == b["per_episode"]
    assert a["all_ok"]


def test_the_benchmark_and_the_cli_accept_the_models():
    assert benchmark._check_operators(("pd", "delayed_pd", "crossover", "impedance"))
    from baselines.experiments.evaluate_config import _arg_operator

    assert _arg_operator("impedance") == "impedance"


def test_a_model_counts_its_own_steps_whatever_env_it_was_built_for():
    env = gym.make(GYM_ID)  # 30 s episodes: a model built here runs the same in 2 s ones
    policy = registry.make_operator("delayed_pd", env)
    env.close()
    a = evaluate(policy, seeds=[0], **FAST)["per_episode"]
    b = evaluate("delayed_pd", seeds=[0], **FAST)["per_episode"]
    assert a == b and a[0]["effort_l2"] > 0
