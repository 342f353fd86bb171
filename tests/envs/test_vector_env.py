"""The batched vector env of ``consensus_env/Operator-v1``: same numbers as single envs
with seeds seed + i, NEXT_STEP autoreset, declared autoreset mode, action validation."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402

import consensus_env  # noqa: E402,F401  (registers consensus_env/Operator-v1)

GYM_ID = "consensus_env/Operator-v1"
NOISE = (0.002, 0.005, 0.01)
N = 3


def make_vec(**kwargs):
    return gym.make_vec(GYM_ID, num_envs=N, vectorization_mode="vector_entry_point", **kwargs)


def same_bits(a, b, what):
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape, (what, a.dtype, a.shape, b.dtype, b.shape)
    assert a.tobytes() == b.tobytes(), (what, a, b)


def compare_info(vinfo, b, sinfo, what):
    for key, value in sinfo.items():
        assert key in vinfo and vinfo["_" + key][b], (what, key)
        v = vinfo[key][b]
        if isinstance(value, str):
            assert v == value, (what, key, v, value)
        else:
            same_bits(np.asarray(v, dtype=np.asarray(value).dtype), value, f"{what} info[{key!r}]")


def run_against_singles(kwargs, seed, steps, action_fn):
    """Step the vector env and N single envs (reset with seed + i) side by side.  When a single
    env terminates or is truncated, the next vector step must be its autoreset: the single env
    is reset (no seed: its generator continues) and the vector env returns that reset
    observation with reward 0 and no termination/truncation.  Returns per-world counts of
    episode ends."""
    venv = make_vec(**kwargs)
    singles = [gym.make(GYM_ID, **kwargs).unwrapped for _ in range(N)]
    space = venv.single_observation_space
    vobs, vinfo = venv.reset(seed=seed)
    assert vobs.shape == (N,) + space.shape and vobs.dtype == np.float32
    pending = [False] * N
    truncs = [0] * N
    for b, env in enumerate(singles):
        obs, info = env.reset(seed=seed + b)
        same_bits(vobs[b], obs, f"reset obs {b}")
        compare_info(vinfo, b, info, f"reset {b}")
    for k in range(steps):
        actions = action_fn(k)
        assert venv.action_space.contains(np.clip(actions, -1, 1).astype(np.float32))
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions)
        assert vrew.shape == (N,) and vterm.shape == (N,) and vtrunc.shape == (N,)
        for b, env in enumerate(singles):
            assert space.contains(vobs[b]) and np.all(np.isfinite(vobs[b]))
            if pending[b]:  # NEXT_STEP autoreset of world b
                obs, info = env.reset()
                rew, term, trunc = 0.0, False, False
                pending[b] = False
            else:
                obs, rew, term, trunc, info = env.step(actions[b])
                if term or trunc:
                    pending[b] = True
                    truncs[b] += 1
            same_bits(vobs[b], obs, f"step {k} obs {b}")
            same_bits(vrew[b], np.float64(rew), f"step {k} reward {b}")
            assert bool(vtrunc[b]) is trunc and bool(vterm[b]) is term, (k, b)
            compare_info(vinfo, b, info, f"step {k} world {b}")
    venv.close()
    return truncs


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(engage_time=0.5, duration=0.25),
        dict(engage_time=0.5, duration=0.25, target="random"),
        dict(engage_time=0.5, duration=0.25, target="random", noise=NOISE, observe="network", robot=2),
        dict(engage_time=0.5, duration=0.3, action_period=0.1, max_force=20.0, w_track=2.0, w_effort=0.01, alpha=0.05),
    ],
    ids=["plain", "random-target", "noise-network-robot2", "custom"],
)
def test_vector_env_matches_single_envs_across_autoresets(kwargs):
    rng = np.random.default_rng(17)
    actions = rng.uniform(-1.3, 1.3, (40, N, 2))
    truncs = run_against_singles(kwargs, seed=100, steps=13, action_fn=lambda k: actions[k])
    assert all(t >= 2 for t in truncs), truncs  # two episode ends and one autoreset in between


def test_vector_env_default_settings_match_single_envs():
    rng = np.random.default_rng(4)
    actions = rng.uniform(-1, 1, (10, N, 2)).astype(np.float32)
    run_against_singles({}, seed=0, steps=10, action_fn=lambda k: actions[k])


def test_one_world_diverging_autoresets_alone():
    """A huge push makes world 1 diverge; it alone terminates and is reset on the next step,
    while the other worlds carry on -- exactly as their single-env twins do."""
    kwargs = dict(engage_time=0.5, duration=0.5, max_force=1e5)
    calm = np.full((N, 2), 1e-4)

    def action_fn(k):
        a = calm.copy()
        if k == 2:
            a[1] = 1.0
        return a

    venv = make_vec(**kwargs)
    venv.reset(seed=7)
    for k in range(3):
        _, _, term, trunc, info = venv.step(action_fn(k))
    assert term.tolist() == [False, True, False] and not trunc.any()
    assert info["status"][1] in ("diverged", "singular") and info["status"][0] == "ok"
    assert info["failed"].tolist() == [False, True, False] and info["failure_price"][1] > 0
    obs, rew, term, trunc, info = venv.step(action_fn(3))
    assert rew[1] == 0.0 and not (trunc.any() or term.any()) and info["status"][1] == "ok" and info["time"][1] == 0.0
    assert info["time"][0] == pytest.approx(4 * 0.05)
    truncs = run_against_singles(kwargs, seed=7, steps=14, action_fn=action_fn)
    assert truncs[1] == truncs[0] + 1  # world 1 had one extra (early) episode end


def test_vector_seed_list_and_unseeded_reset():
    kwargs = dict(engage_time=0.5, duration=0.25, target="random")
    venv = make_vec(**kwargs)
    _, info = venv.reset(seed=[5, 9, 2])
    for b, s in enumerate([5, 9, 2]):
        single = gym.make(GYM_ID, **kwargs).unwrapped
        same_bits(info["target"][b], single.reset(seed=s)[1]["target"], f"target {b}")
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2])
    t1 = venv.reset()[1]["target"].copy()
    t2 = venv.reset()[1]["target"]
    assert not np.array_equal(t1, t2)  # generators continue between unseeded resets


def test_autoreset_mode_declared():
    venv = make_vec(engage_time=0.5, duration=0.25)
    assert isinstance(venv, gym.vector.VectorEnv)
    assert venv.num_envs == N
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.metadata["render_fps"] == pytest.approx(1 / 0.05)
    assert venv.single_action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert venv.action_space.shape == (N, 2)
    single = gym.make(GYM_ID, engage_time=0.5, duration=0.25)
    assert venv.single_observation_space == single.observation_space
    venv.close()


@pytest.mark.parametrize(
    "actions",
    [
        np.zeros((N - 1, 2)),
        np.zeros((N,)),
        np.zeros((N, 3)),
        np.zeros((N, 2, 1)),
        np.zeros(2),
        np.zeros((N + 1, 2)),
        0.0,
    ],
    ids=lambda a: str(np.shape(a)),
)
def test_wrong_action_shapes_raise(actions):
    venv = make_vec(engage_time=0.5, duration=0.25)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape"):
        venv.step(actions)
    # nothing advanced
    _, _, _, _, info = venv.step(np.zeros((N, 2)))
    assert np.allclose(info["time"], 0.05)


def test_non_finite_and_non_numeric_vector_actions_raise():
    venv = make_vec(engage_time=0.5, duration=0.25)
    venv.reset(seed=0)
    bad = np.zeros((N, 2))
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"\[2\].*nan"):
        venv.step(bad)
    bad[2, 1] = -np.inf
    with pytest.raises(ValueError, match=r"\[2\].*inf"):
        venv.step(bad)
    with pytest.raises(ValueError):
        venv.step(np.full((N, 2), "x"))


def test_vector_lifecycle_and_validation():
    venv = make_vec(engage_time=0.5, duration=0.25)
    with pytest.raises(RuntimeError):
        venv.step(np.zeros((N, 2)))
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec(GYM_ID, num_envs=0, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="render_mode"):
        make_vec(render_mode="human")
    with pytest.raises(ValueError, match="alfa"):
        make_vec(alfa=1.0)
    with pytest.raises(ValueError, match="duration"):
        make_vec(duration=0.07)
    venv.close()
    venv.close()


def test_vector_render_rgb_array():
    venv = make_vec(engage_time=0.5, duration=0.25, render_mode="rgb_array")
    assert venv.render() is None
    venv.reset(seed=0)
    frames = venv.render()
    single = gym.make(GYM_ID, engage_time=0.5, duration=0.25, render_mode="rgb_array")
    single.reset(seed=0)
    frame = single.render()
    assert frames.dtype == np.uint8 and frames.shape == (N,) + frame.shape
    np.testing.assert_array_equal(frames[0], frame)
    venv.close()
