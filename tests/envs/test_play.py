"""``play`` driven by scripted pygame events (mouse, keyboard) and a mocked joystick, in
virtual-clock mode: the forces follow each device's law computed here from the env's state, the
HUD shows the env's infos, and the recording replays bit for bit (and a tampered one fails)."""

import time

import numpy as np
import pytest

from consensus_env.apps.play import parse_set, parse_target, play
from consensus_env.cli import main
from consensus_env.recording import DATASET_ID, load_recording, replay

pygame = pytest.importorskip("pygame")
h5py = pytest.importorskip("h5py")

ENV = dict(duration=3.0, action_period=0.05, max_force=40.0)  # a few seconds: 60 agent steps of 0.05 s
K, D = 60.0, 15.0  # the coupling gains the test asks play for


def ev(kind, **attrs):
    return pygame.event.Event(kind, **attrs)


def key(k, down=True):
    return ev(pygame.KEYDOWN if down else pygame.KEYUP, key=k, mod=0, unicode="", scancode=0)


def scripted(script, frames):
    """An event source: ``script[frame]`` (a list) at that frame, [] otherwise, None after ``frames``."""

    def source(frame):
        return None if frame >= frames else list(script.get(frame, []))

    return source


def pixel_to_task(pos, reach, view_px=640):
    """The documented mapping: view box [-0.35 L, 1.05 L] x [-0.5 L, 0.9 L] on view_px pixels."""
    scale = view_px / (1.4 * reach)
    return np.array([-0.35 * reach + pos[0] / scale, 0.9 * reach - pos[1] / scale])


class StateProbe:
    """Reads the operated arm's state from the env just before each step."""

    def __init__(self, robot):
        self.robot, self.x, self.dx, self.cfg = robot, [], [], None

    def __call__(self, env):
        task = env.unwrapped.task
        self.cfg = env.unwrapped.config
        self.x.append(np.array(task.loop.x[self.robot]))
        self.dx.append(np.array(task.loop.dx[self.robot]))


def expected_force(F, max_force):
    """What the env applies for the force F: the float32 action times max_force."""
    a = np.clip(np.asarray(F) / max_force, -1.0, 1.0).astype(np.float32)
    return a.astype(np.float64) * max_force


def check_hud(frames):
    for f in frames:
        for k in ("time", "effort_l2", "effort_l1", "shift_norm", "distance", "status"):
            assert f.hud[k] == f.info[k], (f.frame, k)
    returns = {}
    for f in frames:  # the return so far, summed here from the rewards play got
        if f.reward is not None:
            returns[f.episode] = returns.get(f.episode, 0.0) + f.reward
            assert f.hud["return"] == pytest.approx(returns[f.episode], rel=1e-12, abs=1e-12)
            if "return" in f.info:
                assert f.hud["return"] == f.info["return"]


def test_mouse_coupling_hud_and_exact_replay(tmp_path, capsys):
    robot = 1
    path = [(540, 200)] * 10 + [(540 - 4 * i, 200 + 4 * i) for i in range(30)]  # far (saturated), then close
    script = {
        0: [
            ev(pygame.MOUSEMOTION, pos=(10, 10), rel=(0, 0), buttons=(0, 0, 0)),
            ev(pygame.MOUSEBUTTONDOWN, pos=path[0], button=1),
        ]
    }
    for i, p in enumerate(path[1:], start=1):
        script[i] = [ev(pygame.MOUSEMOTION, pos=p, rel=(3, -2), buttons=(1, 0, 0))]
    script[40] = [ev(pygame.MOUSEBUTTONUP, pos=path[-1], button=1)]
    probe = StateProbe(robot)
    rec_dir = tmp_path / "rec"
    session = play(
        robot=robot,
        alpha=0.05,
        env_kwargs=ENV,
        virtual_clock=True,
        device="mouse",
        stiffness=K,
        damping=D,
        events=scripted(script, 55),
        record=rec_dir,
        before_step=probe,
        window=True,
    )
    assert len(session.frames) == 55 and len(probe.x) == 55
    cfg = probe.cfg
    reach = max(a.l1 + a.l2 for a in cfg.scenario.arms)
    saturated = 0
    for i, f in enumerate(session.frames):
        if i < 40:  # held: the spring-damper from the cursor, saturated along its direction
            p = pixel_to_task(path[min(i, 39)], reach)
            F = K * (p - probe.x[i]) - D * probe.dx[i]
            norm = np.hypot(*F)
            if norm > cfg.max_force:
                F = F * (cfg.max_force / norm)
                saturated += 1
            np.testing.assert_allclose(f.cursor, p, rtol=0, atol=1e-12)
        else:  # released: no force
            F = np.zeros(2)
            assert f.cursor is None
        np.testing.assert_allclose(f.force, expected_force(F, cfg.max_force), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(f.force, F, rtol=1e-6, atol=1e-5 * cfg.max_force)
    assert 0 < saturated < 40, "the script should exercise both the linear and the saturated coupling"
    assert np.hypot(*session.frames[39].force) > 1.0
    check_hud(session.frames)

    # the recording holds exactly what was applied, and replays bit for bit
    rec = load_recording(rec_dir)
    assert rec.seeds == [0] and rec.episodes[0].ended_by == "user" and rec.operator == "human:mouse"
    acts = np.stack([f.action for f in session.frames])
    np.testing.assert_array_equal(rec.episodes[0].actions, acts)
    assert replay(rec_dir, check=True).ok
    assert main(["replay", str(rec_dir), "--check"]) == 0
    assert "check passed" in capsys.readouterr().out

    # a tampered recording fails, naming the first difference
    data = rec_dir / "minari" / DATASET_ID / "data" / "main_data.hdf5"
    with h5py.File(data, "a") as fh:
        acts = fh["episode_0/actions"]
        a = acts[...]
        a[7] = -a[7] + np.float32(0.25)
        acts[...] = a
    assert main(["replay", str(rec_dir), "--check"]) == 1
    err = capsys.readouterr().err
    assert "episode 0, step 8" in err and "observation" in err


def test_keyboard_force_pause_restart_quit(tmp_path):
    script = {
        0: [key(pygame.K_RIGHT)],
        5: [key(pygame.K_UP)],
        10: [key(pygame.K_LSHIFT)],
        12: [key(pygame.K_LSHIFT, False), key(pygame.K_RIGHT, False)],
        15: [key(pygame.K_SPACE)],
        18: [key(pygame.K_SPACE)],
        20: [key(pygame.K_UP, False), key(pygame.K_a)],
        25: [key(pygame.K_r)],
        30: [key(pygame.K_q)],
        31: [key(pygame.K_a, False)],
    }
    rec_dir = tmp_path / "kb"
    session = play(
        env_kwargs=ENV,
        virtual_clock=True,
        device="keyboard",
        fraction=0.5,
        seed=4,
        events=scripted(script, 100),
        record=rec_dir,
        window=False,
    )
    frames = session.frames
    assert len(frames) == 30, "Q quits at once"
    mf = ENV["max_force"]
    s2 = np.sqrt(0.5)
    want = {
        0: (0.5 * mf, 0.0),
        5: (0.5 * mf * s2, 0.5 * mf * s2),
        10: (mf * s2, mf * s2),
        12: (0.0, 0.5 * mf),
        20: (-0.5 * mf, 0.0),
        25: (-0.5 * mf, 0.0),
    }
    current = None
    for f in frames:
        current = want.get(f.frame, current)
        if 15 <= f.frame < 18:
            assert f.paused and f.action is None and f.hud["paused"]
            continue
        np.testing.assert_allclose(f.force, expected_force(current, mf), rtol=1e-12, atol=1e-12)
    steps = [f.step for f in frames]
    assert steps[14] == steps[17] == 15 and steps[18] == 16  # paused frames do not step
    assert [f.episode for f in frames[24:27]] == [0, 1, 1] and frames[25].seed == 5 and frames[25].step == 1
    assert [e["ended_by"] for e in session.episodes] == ["user", "user"]
    check_hud(frames)
    rec = load_recording(rec_dir)
    assert rec.seeds == [4, 5] and [e.steps for e in rec.episodes] == [22, 5]
    result = replay(rec_dir, check=True)
    assert result.ok and result.steps == 27


class MockJoystick:
    def __init__(self):
        self.axes = [0.0, 0.0]

    def get_axis(self, i):
        return self.axes[i]


def test_gamepad_left_stick(tmp_path):
    stick = MockJoystick()
    values = {0: (0.0, 0.0), 3: (0.05, -0.05), 6: (0.6, -0.8), 9: (1.0, 1.0), 12: (-0.3, 0.2)}

    def source(frame):
        if frame >= 15:
            return None
        if frame in values:
            stick.axes = list(values[frame])
        return []

    session = play(
        env_kwargs=ENV,
        virtual_clock=True,
        device="gamepad",
        joystick=stick,
        events=source,
        record=tmp_path / "pad",
        window=False,
    )
    mf, current = ENV["max_force"], None
    for f in session.frames:
        current = values.get(f.frame, current)
        s = np.array([current[0], -current[1]])  # screen y points down: pushing up is +y
        n = np.hypot(*s)
        s = np.zeros(2) if n <= 0.1 else (s / n if n > 1 else s)
        np.testing.assert_allclose(f.force, expected_force(s * mf, mf), rtol=1e-12, atol=1e-12)
    assert replay(tmp_path / "pad", check=True).ok


def test_real_time_pacing_and_slow_motion():
    n = 6
    t0 = time.perf_counter()
    session = play(
        env_kwargs=dict(duration=1.0, action_period=0.05),
        device="keyboard",
        slowmo=2.0,
        events=scripted({}, n),
        window=False,
    )
    elapsed = time.perf_counter() - t0
    assert len(session.frames) == n
    assert elapsed >= 0.95 * n * 2.0 * 0.05, "slow motion x2: each 0.05 s step takes 0.1 s of wall time"
    assert all(f.lag >= 0.0 for f in session.frames)
    assert any("real time" in note for note in session.frames[-1].hud["notes"])


def test_episode_end_waits_for_the_person():
    session = play(
        env_kwargs=dict(duration=0.5, action_period=0.05),
        device="keyboard",
        virtual_clock=True,
        events=scripted({}, 15),
        window=False,
    )
    assert [f.step for f in session.frames][-1] == 10 and session.frames[-1].action is None
    assert len(session.episodes) == 1 and session.episodes[0]["ended_by"] == "env"
    assert session.episodes[0]["steps"] == 10
    assert any("episode over" in note for note in session.frames[-1].hud["notes"])


def test_arguments():
    assert parse_set(["alpha=0.05", "controller=kinematic", "noise=(0.002, 0.005, 0.01)"]) == {
        "alpha": 0.05,
        "controller": "kinematic",
        "noise": (0.002, 0.005, 0.01),
    }
    for bad in (["alpha"], ["1x=2"], ["a=1", "a=2"], ["a=[1,"]):
        with pytest.raises(ValueError, match="--set"):
            parse_set(bad)
    assert parse_target("2.1,0.4") == (2.1, 0.4) and parse_target("random") == "random"
    with pytest.raises(ValueError, match="target"):
        parse_target("2.1;0.4")
    with pytest.raises(ValueError, match="device"):
        play(device="joystick", events=scripted({}, 1))
    with pytest.raises(ValueError, match="slowmo"):
        play(slowmo=0.0, events=scripted({}, 1))
    with pytest.raises(ValueError, match="no_such_option"):
        play(env_kwargs={"no_such_option": 1}, events=scripted({}, 1), window=False)
    with pytest.raises(ValueError, match="alpha"):
        play(alpha=0.1, env_kwargs={"alpha": 0.2}, events=scripted({}, 1))


def test_cli_play_headless(tmp_path, capsys):
    rec = tmp_path / "cli"
    assert (
        main(
            [
                "play",
                "--virtual-clock",
                "--device",
                "keyboard",
                "--max-frames",
                "5",
                "--set",
                "duration=1.0",
                "--set",
                "alpha=0.05",
                "--record",
                str(rec),
            ]
        )
        == 0
    )
    assert "5 steps" in capsys.readouterr().out
    assert load_recording(rec).config["scenario"]["__Scenario__"]["alpha"] == 0.05
    with pytest.raises(SystemExit) as exit_:  # a usage error of the option itself
        main(["play", "--virtual-clock", "--set", "bogus"])
    assert exit_.value.code == 2 and "--set must be NAME=VALUE" in capsys.readouterr().err
