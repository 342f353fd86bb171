"""Recordings: every scripted operator's episode replays bit for bit (``replay --check``), a
tampered one fails naming the first difference, RecordedPolicy refuses other settings and
seeds, several-operator recordings, the settings encoding, and the video helpers."""

import json

import gymnasium as gym
import numpy as np
import pytest

import consensus_env as ce
from consensus_env.cli import main
from consensus_env.envs import GYM_ID
from consensus_env.recording import (
    NPZ,
    SIDECAR,
    RecordedPolicy,
    Recorder,
    decode,
    encode,
    load_recording,
    record_episodes,
    record_parallel_episodes,
    record_video,
    replay,
    write_video,
)

pytest.importorskip("minari")
pytest.importorskip("h5py")
try:
    from baselines.policies import scripted
except ImportError:  # the layout before baselines was split into policies/experiments/training
    from baselines import scripted

SHORT = dict(duration=2.0, action_period=0.05, alpha=0.05)
SHORT_STEPS = 40


def policy_for(name, **env_kwargs):
    env = gym.make(GYM_ID, **env_kwargs)
    try:
        return scripted.make_policy(name, env)
    finally:
        env.close()


def run_env(policy, seed, **env_kwargs):
    env = gym.make(GYM_ID, **env_kwargs)
    obs, _ = env.reset(seed=seed)
    out = dict(obs=[obs], rewards=[], actions=[])
    done = False
    while not done:
        a = policy(obs)
        obs, r, term, trunc, _ = env.step(a)
        out["obs"].append(obs)
        out["rewards"].append(r)
        out["actions"].append(np.asarray(a))
        done = term or trunc
    env.close()
    return out


@pytest.mark.parametrize("name", ["zero", "pd", "proportional"])
def test_scripted_operator_recording_replays_bit_for_bit(name, tmp_path, capsys):
    pol = policy_for(name, **SHORT)
    d = record_episodes(pol, [3], tmp_path / name, operator=name, **SHORT)
    rec = load_recording(d)
    assert rec.kind == "gymnasium" and rec.seeds == [3] and rec.operator == name
    assert rec.env_kwargs == SHORT
    ep = rec.episodes[0]
    assert ep.ended_by == "env" and bool(ep.truncations[-1] or ep.terminations[-1])
    assert ep.actions.dtype == np.float32 and ep.steps == SHORT_STEPS
    # the recording is what a separate run of the operator produces
    ref = run_env(pol, 3, **SHORT)
    np.testing.assert_array_equal(ep.observations, np.stack(ref["obs"]))
    np.testing.assert_array_equal(ep.rewards, np.asarray(ref["rewards"], dtype=np.float64))
    np.testing.assert_array_equal(ep.actions, np.stack(ref["actions"]).astype(np.float32))
    assert len(ep.strings["status"]) == ep.steps + 1
    assert main(["replay", str(d), "--check"]) == 0
    assert "check passed" in capsys.readouterr().out


def test_tampered_reward_and_status_are_named(tmp_path, capsys):
    d = record_episodes(policy_for("pd", **SHORT), [0, 1], tmp_path / "pd", **SHORT)
    import h5py

    from consensus_env.recording import DATASET_ID

    data = d / "minari" / DATASET_ID / "data" / "main_data.hdf5"
    with h5py.File(data, "a") as fh:
        r = fh["episode_1/rewards"][...]
        original = float(r[12])
        r[12] = np.nextafter(r[12], 0.0)  # one ulp: bit for bit means bit for bit
        fh["episode_1/rewards"][...] = r
    assert main(["replay", str(d), "--check"]) == 1
    err = capsys.readouterr().err
    assert "episode 1, step 13" in err and "reward" in err and repr(original) in err
    result = replay(d, check=True)
    assert not result.ok and result.first_difference["field"] == "reward"
    assert (result.first_difference["episode"], result.first_difference["step"]) == (1, 13)

    side = json.loads((d / SIDECAR).read_text())
    side["episodes"][0]["strings"]["status"][5] = "diverged"
    (d / SIDECAR).write_text(json.dumps(side))
    result = replay(d, check=True)
    assert not result.ok and result.first_difference["field"] == "info['status']"
    assert (result.first_difference["episode"], result.first_difference["step"]) == (0, 5)
    assert main(["replay", str(d)]) == 0  # without --check it only re-simulates


def test_other_versions_are_stated(tmp_path, capsys):
    d = record_episodes(policy_for("zero", **SHORT), [0], tmp_path / "z", **SHORT)
    side = json.loads((d / SIDECAR).read_text())
    side["versions"]["pymunk"] = "0.0.1"
    (d / SIDECAR).write_text(json.dumps(side))
    rec = load_recording(d)
    assert "pymunk 0.0.1" in rec.version_note()
    assert main(["replay", str(d), "--check"]) == 0
    out = capsys.readouterr().out
    assert "pymunk 0.0.1" in out and "may differ" in out


def test_recorded_policy_replays_and_refuses(tmp_path):
    kwargs = dict(SHORT, target="random")
    pol = policy_for("proportional", **kwargs)
    d = record_episodes(pol, [5, 6], tmp_path / "p", **kwargs)
    ref = {s: run_env(pol, s, **kwargs) for s in (5, 6)}
    replayer = RecordedPolicy(d)
    assert replayer.seeds == [5, 6]
    env = gym.make(GYM_ID, **kwargs)
    replayer.check_env(env)
    for s in (6, 5):
        replayer.reset(s)
        got = run_env(replayer, s, **kwargs)
        assert got["rewards"] == ref[s]["rewards"]
    with pytest.raises(ValueError, match="seed=7"):
        replayer.reset(7)
    with pytest.raises(ValueError, match="differ"):
        RecordedPolicy(d, gym.make(GYM_ID, **dict(kwargs, alpha=0.1)))
    with pytest.raises(ValueError, match="differ"):
        RecordedPolicy(d, gym.make(GYM_ID, **dict(kwargs, robot=2)))
    # an env that agrees on the settings but starts elsewhere: the observations give it away
    env = gym.make(GYM_ID, **kwargs)
    obs, _ = env.reset(seed=6)
    replayer.reset(5)
    with pytest.raises(ValueError, match="differs from the recording"):
        replayer(obs)
    # batched, as on the vector env: world i reset with seed i
    vec = gym.make_vec(GYM_ID, num_envs=2, vectorization_mode="vector_entry_point", **kwargs)
    obs, _ = vec.reset(seed=[6, 5])
    replayer.reset([6, 5])
    rewards = [[], []]
    done = np.zeros(2, dtype=bool)
    while not done.all():
        obs, r, term, trunc, _ = vec.step(replayer(obs))
        for b in np.flatnonzero(~done):
            rewards[b].append(r[b])
        done |= term | trunc
    assert rewards[0] == ref[6]["rewards"] and rewards[1] == ref[5]["rewards"]
    vec.close()


def test_several_operators(tmp_path, capsys):
    kwargs = dict(
        duration=1.5,
        action_period=0.05,
        operators={"left": 0, "right": 3},
        target={"left": (2.6, 0.9), "right": (1.6, 0.2)},
    )
    par = ce.parallel_env(**kwargs)
    pols = {"left": scripted.PDPolicy.for_env(par), "right": scripted.ProportionalPolicy.for_env(par)}
    d = record_parallel_episodes(pols, [0, 2], tmp_path / "par", **kwargs)
    rec = load_recording(d)
    assert rec.kind == "parallel" and rec.seeds == [0, 2] and (d / NPZ).is_file()
    assert set(rec.episodes[0].actions) == {"left", "right"} and rec.episodes[0].steps == 30
    assert main(["replay", str(d), "--check"]) == 0
    with np.load(d / NPZ) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["ep1.right.actions"][4, 1] += np.float32(0.5)
    np.savez(d / NPZ, **arrays)
    capsys.readouterr()
    assert main(["replay", str(d), "--check"]) == 1
    err = capsys.readouterr().err
    assert "episode 1, step 5, agent left, field observation" in err  # the consensus both agents observe moved


def test_settings_encoding_round_trip():
    net = ce.Network.random(6, seed=3)
    sc = ce.paper_scenario(network=net, alpha=0.05, K=(25.0, 35.0), noise=(0.002, 0.005, 0.01))
    kwargs = {"scenario": sc, "target": (2.1, 0.4), "w_effort": 1e-3 / 3, "observe": "network"}
    back = decode(json.loads(json.dumps(encode(kwargs))))
    assert back["scenario"] == sc and back["scenario"].network == net
    assert back["target"] == (2.1, 0.4) and back["w_effort"] == kwargs["w_effort"]
    with pytest.raises(ValueError, match="env_kwargs\\['callback'\\]"):
        encode({"callback": print}, "env_kwargs")


def test_scenario_object_kwargs_are_recorded(tmp_path):
    sc = ce.paper_scenario(network=ce.Network.ring(6), alpha=0.05)
    d = record_episodes(policy_for("pd", duration=1.0, scenario=sc), [0], tmp_path / "s", duration=1.0, scenario=sc)
    rec = load_recording(d)
    assert rec.env_kwargs["scenario"] == sc
    assert replay(d, check=True).ok


def test_recorder_errors(tmp_path):
    d = record_episodes(policy_for("zero", **SHORT), [0], tmp_path / "z", **SHORT)
    with pytest.raises(ValueError, match="already holds a recording"):
        Recorder(gym.make(GYM_ID, **SHORT), d)
    with pytest.raises(ValueError, match="not a recording"):
        load_recording(tmp_path)
    with pytest.raises(ValueError, match="seeds"):
        record_episodes(policy_for("zero", **SHORT), [], tmp_path / "e", **SHORT)
    with pytest.raises(ValueError, match="unknown keyword"):
        record_episodes(policy_for("zero", **SHORT), [0], tmp_path / "u", bogus=1)
    rec = Recorder(gym.make(GYM_ID, **SHORT), tmp_path / "r")
    with pytest.raises(RuntimeError, match="reset"):
        rec.step(np.zeros(2))
    with pytest.raises(ValueError, match="seed"):
        rec.reset(seed=-1)
    rec.close()
    assert not (tmp_path / "r" / SIDECAR).exists()  # nothing stepped, nothing written


def test_videos(tmp_path):
    pytest.importorskip("imageio")
    import imageio.v3 as iio

    frames = [np.full((64, 96, 3), v, dtype=np.uint8) for v in (0, 120, 250)]
    gif = write_video(frames, tmp_path / "a.gif", fps=10)
    assert gif.suffix == ".gif" and len(iio.imread(gif, index=None)) == 3
    mp4 = write_video(frames, tmp_path / "a.mp4", fps=10)
    assert mp4.suffix == ".mp4" and mp4.stat().st_size > 0  # imageio-ffmpeg is installed with the record extra
    assert len(iio.imread(mp4, index=None)) == 3
    with pytest.raises(ValueError, match="fps"):
        write_video(frames, tmp_path / "b.gif", fps=0)
    with pytest.raises(ValueError, match="frames"):
        write_video([], tmp_path / "c.gif", fps=10)
    out = record_video(policy_for("pd", duration=0.5), tmp_path / "ep.gif", seed=0, duration=0.5, action_period=0.05)
    video = iio.imread(out, index=None)
    env = gym.make(GYM_ID, render_mode="rgb_array", duration=0.5, action_period=0.05)
    env.reset(seed=0)
    first = env.render()
    env.close()
    assert len(video) == 11 and video[0].shape[:2] == first.shape[:2]  # the reset frame and one per step


def test_failed_episode_is_recorded_and_replays(tmp_path):
    """A closed loop that breaks ends the episode (terminated on Operator-v1); the recording
    keeps how it ended, and the view reports the status."""
    kwargs = dict(max_force=1e5, engage_time=0.5, duration=2.0, action_period=0.05)
    d = record_episodes(lambda obs: np.ones(2, dtype=np.float32), [0], tmp_path / "f", **kwargs)
    ep = load_recording(d).episodes[0]
    assert ep.ended_by == "env" and ep.steps < 40
    assert bool(ep.terminations[-1] or ep.truncations[-1])
    assert ep.strings["status"][-1] in ("diverged", "singular") and ep.strings["status"][0] == "ok"
    assert replay(d, check=True).ok
    env = gym.make(GYM_ID, render_mode="rgb_array", **kwargs)
    env.reset(seed=0)
    for a in ep.actions:
        *_, info = env.step(a)
    env.render()
    hud = env.unwrapped._renderer.last_hud
    assert hud["status"] == info["status"] == ep.strings["status"][-1]
    if "failed" in info:  # Operator-v1 reports the failure and its price; the HUD shows both
        assert hud["failed"] == info["failed"] and bool(info["failed"])
        assert hud["failure_price"] == info["failure_price"]
        assert any("FAILED" in line for line, _ in env.unwrapped._renderer.last_hud_lines)
    env.close()


@pytest.mark.parametrize("preset", ["paper", "jitter", "lossy", "switching"])
def test_every_network_model_is_recorded_with_all_its_settings(preset):
    """A recording keeps the whole network model (history, jitter, loss, seed, switching), so a
    replay runs on the recorded network, not on a constant-delay look-alike."""
    import json

    from consensus_env.network import Network
    from consensus_env.recording import decode, encode

    net = Network.preset(preset)
    back = decode(json.loads(json.dumps(encode(net))))
    assert back == net and type(back) is type(net)
    sc = ce.paper_scenario(network=net)
    assert decode(json.loads(json.dumps(encode(sc)))) == sc


def test_a_recording_made_before_an_info_key_was_added_still_checks():
    """``replay --check`` compares every recorded info key; a key the env added since (here
    ``force_applied``, as a recording of an earlier version lacks it) is not a difference, and a
    recorded key the replay no longer gives is one."""
    from consensus_env import replaying

    env = ce.OperatorEnv(alpha=1.0, plant="analytic", duration=1.0, engage_time=0.5)
    obs, info = env.reset(seed=0)
    env.close()
    nums, strs = replaying.split_info(info)
    old = {k: [v] for k, v in nums.items() if k != "force_applied"}
    strings = {k: [v] for k, v in strs.items()}
    where = dict(episode=0, step=0, agent=None)
    assert replaying._first(replaying._step_diffs([obs], old, strings, 0, obs, info, where)) is None
    fewer = {k: v for k, v in info.items() if k != "effort_l2"}
    diff = replaying._first(replaying._step_diffs([obs], old, strings, 0, obs, fewer, where))
    assert diff is not None and diff["field"] == "info['effort_l2']" and diff["replayed"] == "<absent>"
