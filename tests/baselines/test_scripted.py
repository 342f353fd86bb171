"""Scripted operators of ``baselines.policies.scripted``: their actions against the formulas, evaluated on
the env's true state, and their effect over a whole episode."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import consensus_env as ce  # noqa: E402
from baselines.policies.scripted import SCRIPTED, PDPolicy, ProportionalPolicy, ZeroPolicy, make_policy  # noqa: E402
from consensus_env.envs import GYM_ID  # noqa: E402

FAST = dict(engage_time=0.5, duration=3.0)
REACH = max(a.l1 + a.l2 for a in ce.PAPER_ARMS)
EPS32 = 2.0**-24  # float32 unit roundoff


def tolerance(kd, kp, max_force):
    """Bound on |policy(obs) - exact| in action units: the policy sees float32 observations,
    positions in units of L (|value| <= 3) and velocities in units of 2 m/s (|value| <= 5), each
    rounded with relative error <= 2^-24; the action itself is rounded to float32."""
    pos_err = 3.0 * EPS32 * REACH  # m, on x - x_h and on c - x_h
    vel_err = 5.0 * EPS32 * 2.0  # m/s, on x'
    return 2.0 * (kp * pos_err + kd * vel_err) / max_force + 2.0 * EPS32


def drive(env, policy, steps, check):
    """Step ``env`` (a Gymnasium env) with ``policy``; before each step call ``check(obs, action)``."""
    obs, _ = env.reset(seed=0)
    for _ in range(steps):
        action = policy(obs)
        check(obs, action)
        obs, _, _, truncated, _ = env.step(action)
        if truncated:
            obs, _ = env.reset()


def test_zero_policy_outputs_zeros():
    env = gym.make(GYM_ID, **FAST)
    pol = ZeroPolicy.for_env(env)
    obs, _ = env.reset(seed=0)
    a = pol(obs)
    assert a.dtype == np.float32 and a.shape == (2,)
    np.testing.assert_array_equal(a, np.zeros(2))
    assert env.action_space.contains(a)
    batch = pol(np.random.default_rng(0).normal(size=(5, 9)).astype(np.float32))
    assert batch.shape == (5, 2) and not batch.any()
    net = ce.parallel_env(observe="network", **FAST)
    o = net.reset(seed=0)[0]["operator_0"]
    assert not ZeroPolicy.for_env(net)(o).any()


@pytest.mark.parametrize(
    "kwargs,gains",
    [
        (dict(FAST), {}),
        (dict(FAST, max_force=10.0), {}),  # large errors: the action clips
        (dict(FAST, robot=2, target="random", observe="network"), {}),
        (dict(FAST, max_force=25.0, alpha=0.05), dict(kd=5.0, kp=12.0)),
    ],
    ids=["defaults", "clipping", "robot2-random-network", "custom-gains"],
)
def test_pd_policy_is_the_papers_pd_law(kwargs, gains):
    env = gym.make(GYM_ID, **kwargs)
    task = env.unwrapped.task
    robot = kwargs.get("robot", 0)
    max_force = kwargs.get("max_force", 40.0)
    kd, kp = gains.get("kd", 15.0), gains.get("kp", 30.0)  # documented defaults (Sec. V-B)
    policy = PDPolicy.for_env(env, **gains)
    tol = tolerance(kd, kp, max_force)
    clipped = []

    def check(obs, action):
        x, dx = task.loop.x[robot], task.loop.dx[robot]
        xh = task.targets[0, 0]
        raw = -(kd * dx + kp * (x - xh)) / max_force
        expected = np.clip(raw, -1.0, 1.0)
        assert action.dtype == np.float32 and action.shape == (2,)
        np.testing.assert_allclose(action, expected, rtol=0, atol=tol)
        clipped.append(bool(np.any(np.abs(raw) > 1.0)))

    drive(env, policy, 70, check)  # crosses one reset (60 steps per episode)
    if max_force == 10.0:
        assert any(clipped) and not all(clipped)


def test_proportional_policy_pushes_the_consensus():
    env = gym.make(GYM_ID, max_force=20.0, **FAST)
    task = env.unwrapped.task
    policy = ProportionalPolicy.for_env(env)
    tol = tolerance(15.0, 30.0, 20.0)

    def check(obs, action):
        c = task.loop.x.mean(axis=0)
        xh = task.targets[0, 0]
        expected = np.clip(-(15.0 * task.loop.dx[0] + 30.0 * (c - xh)) / 20.0, -1, 1)
        np.testing.assert_allclose(action, expected, rtol=0, atol=tol)

    drive(env, policy, 40, check)


def test_policies_work_on_every_env_flavour():
    penv = ce.parallel_env(operators={"operator_0": 0, "operator_1": 4}, max_force=30.0, **FAST)
    aec = ce.env(max_force=30.0, **FAST)
    venv = gym.make_vec(GYM_ID, num_envs=2, vectorization_mode="vector_entry_point", max_force=30.0, **FAST)
    genv = gym.make(GYM_ID, max_force=30.0, **FAST)
    for e in (penv, aec, venv, genv):
        p = PDPolicy.for_env(e)
        assert p.max_force == 30.0 and p.reach == pytest.approx(REACH)
    vobs, _ = venv.reset(seed=0)
    p = PDPolicy.for_env(venv)
    batch = p(vobs)
    assert batch.shape == (2, 2)
    np.testing.assert_array_equal(batch, np.stack([p(o) for o in vobs]))
    with pytest.raises(ValueError, match="9"):
        p(np.zeros(8, dtype=np.float32))
    with pytest.raises(ValueError):
        PDPolicy.for_env(object())


def test_make_policy():
    env = gym.make(GYM_ID, **FAST)
    assert set(SCRIPTED) == {"zero", "pd", "proportional"}
    assert isinstance(make_policy("pd", env), PDPolicy)
    assert isinstance(make_policy("zero", env), ZeroPolicy)
    assert isinstance(make_policy("proportional", env, kp=3.0), ProportionalPolicy)
    assert make_policy("proportional", env, kp=3.0).kp == 3.0
    with pytest.raises(ValueError, match="human"):
        make_policy("human", env)


def test_operators_beat_the_zero_operator_over_a_full_episode():
    """alpha = 0.05 (Sec. V-B): over a whole default episode, both operators that push toward the
    target end closer to it than doing nothing."""
    env = gym.make(GYM_ID, alpha=0.05)
    final = {}
    for name in ("zero", "pd", "proportional"):
        policy = make_policy(name, env)
        obs, info = env.reset(seed=0)
        start = info["distance"]
        truncated, steps = False, 0
        while not truncated:
            obs, _, terminated, truncated, info = env.step(policy(obs))
            assert not terminated
            steps += 1
        assert steps == round(30.0 / 0.05) and info["status"] == "ok"  # the documented default episode
        final[name] = (start, info["distance"], info["effort_l2"])
    assert final["zero"][2] == 0.0
    for name in ("pd", "proportional"):
        assert final[name][1] < final["zero"][1], final
        assert final[name][1] < final[name][0]  # and closer than where the episode started
        assert final[name][2] > 0.0
