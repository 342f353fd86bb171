"""The view: one shared task frame, HUD numbers equal to the env's infos, rgb_array == human."""

import gymnasium as gym
import numpy as np
import pytest

import consensus_env as ce
from consensus_env.envs import GYM_ID
from consensus_env.envs.rendering import ARM_COLOURS, Renderer

pygame = pytest.importorskip("pygame")

SHORT = dict(duration=2.0)


def _pixel(frame, renderer, p):
    col, row = renderer.task_to_pixel(p)
    return tuple(int(v) for v in frame[row, col])


def test_frame_size_and_mapping_round_trip():
    env = gym.make(GYM_ID, render_mode="rgb_array", **SHORT)
    env.reset(seed=0)
    frame = env.render()
    r = env.unwrapped._renderer
    assert frame.shape == (r.size[1], r.size[0], 3) and r.size[0] >= 800 and r.size[1] >= 600
    for p in [(0.0, 0.0), (2.6, 0.9), (-1.0, 2.5)]:
        back = r.pixel_to_task(r.task_to_pixel(p))
        assert np.all(np.abs(back - p) <= 0.5 / r.scale + 1e-12)  # within half a pixel
    # every arm's base is the origin of the shared frame: all first links start at one pixel
    base = r.task_to_pixel((0.0, 0.0))
    assert 0 < base[0] < r.view_px and 0 < base[1] < r.view_px
    env.close()


@pytest.mark.parametrize("size", [(640, 480), (799, 600), (800, 599), "big"])
def test_small_or_bad_sizes_are_rejected(size):
    with pytest.raises(ValueError, match="size"):
        Renderer(ce.paper_scenario().arms, 20, size=size)


def test_view_follows_the_arms():
    env = gym.make(GYM_ID, render_mode="rgb_array", alpha=0.05, **SHORT)
    env.reset(seed=0)
    f0 = env.render()
    r = env.unwrapped._renderer
    task = env.unwrapped.task
    x0 = np.array(task.loop.x[0])
    for _ in range(15):
        env.step(np.array([1.0, 1.0], dtype=np.float32))
    env.step(np.zeros(2, dtype=np.float32))  # no force: nothing drawn over the end-effector's centre
    f1 = env.render()
    x1 = np.array(task.loop.x[0])
    moved_px = np.hypot(*np.subtract(r.task_to_pixel(x1), r.task_to_pixel(x0)))
    assert moved_px > 10, "the pushed arm should have moved visibly"
    assert _pixel(f1, r, x1) == ARM_COLOURS[0]  # the operated arm's end-effector is where the arm is
    view = slice(0, r.view_px)
    assert not np.array_equal(f0[view, view], f1[view, view]), "the task-space view must change as the arms move"
    env.close()


def test_hud_numbers_are_the_infos():
    env = gym.make(GYM_ID, render_mode="rgb_array", controller="kinematic", alpha=0.0, KI=3.0, **SHORT)
    _, info = env.reset(seed=0)
    env.render()
    r = env.unwrapped._renderer
    total = 0.0
    for t in range(12):
        _, reward, _, _, info = env.step(np.array([0.5, -0.25 * (t % 3)], dtype=np.float32))
        total += reward
        env.render()
        hud = r.last_hud
        for key in ("time", "effort_l2", "effort_l1", "shift_norm", "distance", "status"):
            assert hud[key] == info[key], key
        if "return" in info:
            assert hud["return"] == info["return"]
            assert hud["return"] == pytest.approx(total, rel=1e-12, abs=1e-12)
        assert hud["alpha"] == 0.0 and hud["KI"] == 3.0 and hud["controller"] == "kinematic"
    env.close()
    env = gym.make(GYM_ID, render_mode="rgb_array", alpha=0.05, **SHORT)  # dynamic: no KI on the HUD
    env.reset(seed=0)
    env.render()
    assert "KI" not in env.unwrapped._renderer.last_hud
    assert not any("KI" in line for line, _ in env.unwrapped._renderer.last_hud_lines)
    env.close()


def test_rgb_array_and_human_show_the_same_pixels():
    actions = [np.array([0.8, -0.3], dtype=np.float32), np.array([-1.0, 0.6], dtype=np.float32)] * 4
    rgb = gym.make(GYM_ID, render_mode="rgb_array", **SHORT)
    human = gym.make(GYM_ID, render_mode="human", **SHORT)
    rgb.reset(seed=3)
    human.reset(seed=3)
    for a in actions:
        rgb.step(a)
        human.step(a)  # human mode renders (draws and blits) on every step
        frame = rgb.render()
        shown = human.unwrapped._renderer.window_pixels()
        assert shown is not None and shown.shape == frame.shape
        np.testing.assert_array_equal(shown, frame)
    rgb.close()
    human.close()


def test_parallel_env_and_vector_env_frames():
    par = ce.parallel_env(
        render_mode="rgb_array", operators={"a": 0, "b": 3}, target={"a": (2.6, 0.9), "b": (1.6, 0.2)}, **SHORT
    )
    par.reset(seed=0)
    par.step({"a": np.array([1.0, 0.0]), "b": np.array([0.0, -1.0])})
    frame = par.render()
    r = par._renderer
    assert set(r.last_hud["operators"]) == {"a", "b"}
    for target in ((2.6, 0.9), (1.6, 0.2)):  # both targets drawn: a black cross ring at each
        assert _pixel(frame, r, target) == (0, 0, 0)
    par.close()
    vec = gym.make_vec(
        GYM_ID, num_envs=2, vectorization_mode="vector_entry_point", render_mode="rgb_array", target="random", **SHORT
    )
    vec.reset(seed=[0, 1])
    frames = vec.render()
    assert frames.shape[0] == 2 and not np.array_equal(frames[0], frames[1])  # different random targets
    vec.close()


def test_graph_inset_shows_the_network():
    def inset(network):
        env = gym.make(GYM_ID, render_mode="rgb_array", network=network, **SHORT)
        env.reset(seed=0)
        frame = env.render()
        r = env.unwrapped._renderer
        env.close()
        return frame[-300:, r.view_px :]  # the inset, below the HUD

    paper = inset(ce.Network.paper())
    ring = inset(ce.Network.ring(6))
    heavy = inset(ce.Network.ring(6, weight=1.5))
    assert not np.array_equal(paper, ring)  # other edges, other gammas
    assert not np.array_equal(ring, heavy)  # other weights are written on the inset
