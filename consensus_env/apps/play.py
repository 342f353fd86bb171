"""``consensus-env play``: a person in the operator's seat.

A pygame window shows the networked arms (see :mod:`consensus_env.envs.rendering`); the person
pushes one arm's end-effector with a mouse (virtual coupling), the keyboard or a gamepad (see
:mod:`consensus_env.envs.devices`).  Every frame is one agent step of the Gymnasium operator env:
the device's force is sampled once, becomes the action ``a = F / max_force``, and the env steps.

Controls: space pauses and resumes, R restarts with the next seed (``seed``, ``seed + 1``, ...),
Esc or Q quits (closing the window too).

Time: by default the simulation is paced to the wall clock, one agent step of ``action_period``
simulated seconds every ``slowmo * action_period`` wall seconds.  Physics is never skipped: a
frame that takes longer than its slot (a slow machine, a busy core) makes the simulation fall
behind; the schedule then slides by the overrun (it does not race to catch up), and the HUD
shows the total time lost.  ``virtual_clock`` steps as fast as it runs, for tests and headless
recording.

The loop takes its events from ``events(frame)`` (default: ``pygame.event.get()``), a callable
returning the pygame events of each frame, or None to end the session; mouse positions are read
from the events (``event.pos``).  So a test drives it with scripted ``pygame.event.Event``
objects and a mock joystick.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..control import CONTROLLERS
from ..envs.devices import (
    DEFAULT_DAMPING,
    DEFAULT_STIFFNESS,
    DEVICES,
    force_to_action,
    make_device,
)
from ..options import ALPHA, CONTROLLER, KI, RECORD, SEED, SET, TARGET, parse_set

__all__ = ["play", "PlaySession", "FrameLog", "add_arguments", "run", "parse_target", "parse_set"]


@dataclass
class FrameLog:
    """One frame of a session: the action stepped and its reward (None when paused or over),
    the force the env applied (``info["force"]``), the coupling cursor (m, or None), the HUD
    numbers the renderer drew and the env's info after the step."""

    frame: int
    episode: int
    seed: int
    step: int
    action: np.ndarray | None
    reward: float | None
    force: np.ndarray | None
    cursor: np.ndarray | None
    hud: dict
    info: dict
    paused: bool
    lag: float


@dataclass
class PlaySession:
    """What :func:`play` did: every frame, each episode's summary, the recording directory and the
    last frame drawn."""

    frames: list = field(default_factory=list)
    episodes: list = field(default_factory=list)
    record_dir: str | None = None
    last_frame: np.ndarray | None = None  #: the last frame drawn, (H, W, 3) uint8


def parse_target(text):
    """``"paper"`` -> the paper's x_h, ``"random"``, or ``"X,Y"`` -> (X, Y) in metres."""
    if not isinstance(text, str):
        return text
    if text == "paper":
        from ..envs.core import DEFAULT_TARGET

        return tuple(DEFAULT_TARGET)
    if text == "random":
        return "random"
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"target must be 'paper', 'random' or 'X,Y' in metres, got {text!r}") from None
    return (x, y)


def _default_events(frame: int):
    import pygame

    return pygame.event.get()


def _check_number(name, value, *, positive=False):
    if (
        not isinstance(value, (int, float, np.integer, np.floating))
        or isinstance(value, bool)
        or not np.isfinite(value)
    ):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return float(value)


def play(
    *,
    robot: int = 0,
    alpha: float | None = None,
    controller: str | None = None,
    KI: float | None = None,
    target="paper",
    seed: int = 0,
    device: str = "mouse",
    slowmo: float = 1.0,
    virtual_clock: bool = False,
    record=None,
    env_kwargs: dict | None = None,
    events=None,
    joystick=None,
    max_frames: int | None = None,
    stiffness: float = DEFAULT_STIFFNESS,
    damping: float = DEFAULT_DAMPING,
    fraction: float = 0.5,
    window: bool = True,
    before_step=None,
    env_id: str | None = None,
) -> PlaySession:
    """Play the operator task (see the module doc); returns the :class:`PlaySession`.

    ``robot``: the operated arm; ``alpha``, ``controller``, ``KI`` (kinematic only), ``target``
    (``"paper"``, ``"random"``, ``(x, y)`` or ``"X,Y"``) and ``env_kwargs`` (any other env or
    Scenario keyword) set the env (``env_id``, default ``consensus_env.envs.GYM_ID``);
    ``device``: ``"mouse"``, ``"keyboard"`` or ``"gamepad"`` (``joystick``: the pygame
    joystick or an object with ``get_axis``), with the coupling ``stiffness`` (N/m) and
    ``damping`` (N s/m) and the keyboard ``fraction`` of ``max_force``; ``slowmo``: wall
    seconds per simulated second; ``virtual_clock``: no pacing; ``record``: a directory to
    record every episode in (:class:`consensus_env.recording.Recorder`); ``events``: the event
    source; ``max_frames``: stop after that many frames; ``window``: show the frames (else draw
    off-screen only); ``before_step(env)``: called just before each env step."""
    import gymnasium as gym
    import pygame

    import consensus_env  # noqa: F401 - registers the env ids

    from ..envs import GYM_ID
    from ..envs.rendering import Renderer, scene_from_task

    if device not in DEVICES:
        raise ValueError(f"device must be one of {DEVICES}, got {device!r}")
    if controller is not None and controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    slowmo = _check_number("slowmo", slowmo, positive=True)
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    if max_frames is not None and (not isinstance(max_frames, (int, np.integer)) or max_frames < 1):
        raise ValueError(f"max_frames must be a positive int or None, got {max_frames!r}")
    if events is not None and not callable(events):
        raise ValueError(f"events must be a callable frame -> list of pygame events, got {events!r}")
    kwargs = dict(env_kwargs or {})
    for name, value in (("alpha", alpha), ("controller", controller), ("KI", KI)):
        if value is not None:
            if name in kwargs:
                raise ValueError(f"{name} given both as an argument and in env_kwargs")
            kwargs[name] = value
    for reserved in ("robot", "target", "render_mode"):
        if reserved in kwargs:
            raise ValueError(f"{reserved} is an argument of play(), not an env keyword here")
    kwargs["target"] = parse_target(target)
    env = gym.make(env_id or GYM_ID, robot=robot, **kwargs)
    if record is not None:
        from ..recording import Recorder

        env = Recorder(env, record, operator=f"human:{device}")
    session = PlaySession(record_dir=None if record is None else str(record))
    try:
        _loop(
            env,
            session,
            robot=robot,
            seed=int(seed),
            device=device,
            slowmo=slowmo,
            virtual_clock=virtual_clock,
            events=events or _default_events,
            joystick=joystick,
            max_frames=max_frames,
            stiffness=stiffness,
            damping=damping,
            fraction=fraction,
            window=window,
            before_step=before_step,
            Renderer=Renderer,
            scene_from_task=scene_from_task,
            pygame=pygame,
        )
    finally:
        env.close()
    return session


def _loop(
    env,
    session,
    *,
    robot,
    seed,
    device,
    slowmo,
    virtual_clock,
    events,
    joystick,
    max_frames,
    stiffness,
    damping,
    fraction,
    window,
    before_step,
    Renderer,
    scene_from_task,
    pygame,
):
    task_env = env.unwrapped
    cfg = task_env.config
    renderer = Renderer(cfg.scenario.arms, 1.0 / cfg.action_period)
    pygame.init()
    if window:
        renderer.open_window(f"consensus_env play: robot {robot + 1}, {device}")
    view = renderer.view_px
    dev = make_device(
        device,
        cfg.max_force,
        to_task=renderer.pixel_to_task,
        joystick=joystick,
        inside=lambda p: 0 <= p[0] < view and 0 <= p[1] < view,
        k=stiffness,
        d=damping,
        fraction=fraction,
    )
    agent = cfg.agents[0]
    period = slowmo * cfg.action_period

    episode, cur_seed = 0, seed
    _, info = env.reset(seed=cur_seed)
    dev.reset()
    ret, steps, done, paused = 0.0, 0, False, False
    lag = 0.0
    clock_start = time.perf_counter()
    slots = 0
    frame = 0

    def summary(ended_by):
        session.episodes.append(
            {
                "episode": episode,
                "seed": cur_seed,
                "steps": steps,
                "return": ret,
                "status": info.get("status"),
                "ended_by": ended_by,
            }
        )

    running = True
    try:
        while running:
            if max_frames is not None and frame >= max_frames:
                break
            evs = events(frame)
            if evs is None:
                break
            restart = False
            for ev in evs:
                if ev.type == pygame.QUIT or (ev.type == pygame.KEYDOWN and ev.key in (pygame.K_ESCAPE, pygame.K_q)):
                    running = False
                elif ev.type == pygame.KEYDOWN and ev.key == pygame.K_SPACE:
                    paused = not paused
                    clock_start, slots = time.perf_counter(), 0  # resume on a fresh schedule
                elif ev.type == pygame.KEYDOWN and ev.key == pygame.K_r:
                    restart = True
                dev.handle(ev)
            if not running:
                break
            if restart:
                summary("env" if done else "user")
                episode += 1
                cur_seed = seed + episode
                _, info = env.reset(seed=cur_seed)  # the device keeps what the hand holds
                ret, steps, done = 0.0, 0, False
                clock_start, slots = time.perf_counter(), 0
            action = reward = None
            if not paused and not done:
                task = task_env.task
                x = np.array(task.loop.x[robot])
                dx = np.array(task.loop.dx[robot])
                if before_step is not None:
                    before_step(env)
                action = force_to_action(dev.force(x, dx), cfg.max_force)
                _, reward, terminated, truncated, info = env.step(action)
                reward = float(reward)
                ret += reward
                steps += 1
                done = bool(terminated or truncated)
            cursor = dev.cursor()
            notes = [f"robot {robot + 1} by {device}; seed {cur_seed}"]
            if not virtual_clock:
                notes.append(f"real time x{1.0 / slowmo:.3g}; behind by {lag:.2f} s")
            if paused:
                notes.append("PAUSED (space resumes)")
            if done:
                notes.append(f"episode over ({info.get('status')}): R new, Q quit")
            notes.append("space pause, R restart, Esc/Q quit")
            session.last_frame = renderer.draw(
                scene_from_task(
                    task_env.task,
                    0,
                    returns={agent: ret},
                    cursor=cursor,
                    notes=notes,
                    extra={"lag": lag, "paused": paused, "seed": cur_seed, "episode": episode},
                )
            )
            if window:
                renderer.present()
            session.frames.append(
                FrameLog(
                    frame=frame,
                    episode=episode,
                    seed=cur_seed,
                    step=steps,
                    action=action,
                    reward=reward,
                    force=None if action is None else np.array(info["force"]),
                    cursor=None if cursor is None else np.array(cursor),
                    hud=dict(renderer.last_hud),
                    info=dict(info),
                    paused=paused,
                    lag=lag,
                )
            )
            frame += 1
            if not virtual_clock:
                slots += 1
                deadline = clock_start + slots * period
                now = time.perf_counter()
                if now < deadline:
                    time.sleep(deadline - now)
                else:  # the frame overran its slot: the schedule slides, nothing is skipped
                    lag += now - deadline
                    clock_start += now - deadline
    finally:  # what was played goes to disk first (a Recorder's close), the window after
        summary("env" if done else "user")
        try:
            env.close()
        finally:
            renderer.close()


# --- command line -----------------------------------------------------------------------------------
def _positive_float(name):
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not np.isfinite(v) or v <= 0:
            raise argparse.ArgumentTypeError(f"{name} must be > 0, got {text!r}")
        return v

    return parse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", type=int, default=0, help="the operated arm (0-based index; robot 1 is 0)")
    ALPHA.add(parser, default=None)
    CONTROLLER.add(parser, default=None, help="embedded controller (default: the env's)")
    KI.add(parser)
    TARGET.add(parser)
    SEED.add(parser, default=0, help="seed of the first episode; R uses the next ones")
    parser.add_argument("--device", choices=DEVICES, default="mouse")
    parser.add_argument(
        "--slowmo",
        type=_positive_float("--slowmo"),
        default=1.0,
        help="wall seconds per simulated second (2 = half speed)",
    )
    parser.add_argument("--virtual-clock", action="store_true", help="step as fast as it runs (no pacing)")
    RECORD.add(parser)
    SET.add(parser, help="any env or Scenario keyword, VALUE a Python literal (repeatable)")
    parser.add_argument(
        "--stiffness",
        type=_positive_float("--stiffness"),
        default=DEFAULT_STIFFNESS,
        help="mouse coupling stiffness k, N/m",
    )
    parser.add_argument("--damping", type=float, default=DEFAULT_DAMPING, help="mouse coupling damping d, N s/m")
    parser.add_argument(
        "--fraction",
        type=_positive_float("--fraction"),
        default=0.5,
        help="keyboard force as a fraction of max_force (Shift: full)",
    )
    parser.add_argument("--max-frames", type=int, default=None, help="stop after this many frames")


def run(args: argparse.Namespace) -> int:
    try:
        session = play(
            robot=args.robot,
            alpha=args.alpha,
            controller=args.controller,
            KI=args.KI,
            target=args.target,
            seed=args.seed,
            device=args.device,
            slowmo=args.slowmo,
            virtual_clock=args.virtual_clock,
            record=args.record,
            env_kwargs=dict(args.set or {}),
            stiffness=args.stiffness,
            damping=args.damping,
            fraction=args.fraction,
            max_frames=args.max_frames,
        )
    except ValueError as exc:
        print(f"consensus-env play: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("consensus-env play: interrupted", file=sys.stderr)
        _print_recorded(args.record)
        return 130
    except Exception as exc:  # noqa: BLE001 - pygame.error: no display to open, or it went away
        import pygame

        if not isinstance(exc, pygame.error):
            raise
        print(
            f"consensus-env play: pygame failed ({exc}); without a display use "
            f"SDL_VIDEODRIVER=dummy and --virtual-clock",
            file=sys.stderr,
        )
        _print_recorded(args.record)
        return 2
    for ep in session.episodes:
        print(
            f"episode {ep['episode']} (seed {ep['seed']}): {ep['steps']} steps, return {ep['return']:.4f}, "
            f"status {ep['status']}, ended by {ep['ended_by']}"
        )
    _print_recorded(session.record_dir)
    return 0


def _print_recorded(record_dir) -> None:
    """Say where the session was recorded (a play cut short included), or that nothing was."""
    if record_dir:
        from ..recording import SIDECAR

        if (Path(record_dir) / SIDECAR).is_file():
            print(f"recorded in {record_dir} (consensus-env replay {record_dir} --check)")
        else:
            print(f"nothing recorded in {record_dir}: no episode had a step")
