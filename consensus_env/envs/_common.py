"""Helpers shared by the env API classes: action validation, spaces, rendering glue."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from .core import OperatorTask, TaskConfig
from .rendering import Renderer

RENDER_MODES = ("human", "rgb_array")


def check_action(agent: str, action) -> np.ndarray:
    """A finite numeric action of shape (2,) as float64; anything else raises ValueError naming
    the agent and the value.  Finite values outside [-1, 1] are clipped later (and counted)."""
    try:
        arr = np.asarray(action)
    except Exception:  # noqa: BLE001 - anything numpy cannot even wrap
        raise ValueError(f"action of {agent!r} must be a numeric array of shape (2,), got {action!r}") from None
    if arr.dtype == object or arr.dtype.kind not in "iuf":
        raise ValueError(
            f"action of {agent!r} must be a real numeric array of shape (2,), got {action!r} (dtype {arr.dtype})"
        )
    if arr.shape != (2,):
        raise ValueError(f"action of {agent!r} must have shape (2,), got shape {arr.shape}: {action!r}")
    arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"action of {agent!r} must be finite, got {arr.tolist()}")
    return arr


def check_render_mode(render_mode):
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}")
    return render_mode


def action_space(seed=None) -> spaces.Box:
    return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32, seed=seed)


def observation_space(cfg: TaskConfig) -> spaces.Box:
    lo, hi = cfg.obs_bounds()
    return spaces.Box(lo, hi, dtype=np.float32)


def state_space(cfg: TaskConfig) -> spaces.Box:
    return spaces.Box(-10.0, 10.0, shape=(cfg.state_dim,), dtype=np.float32)


def render_fps(cfg: TaskConfig):
    """Frames per second of one frame per agent step (an int when exact)."""
    fps = 1.0 / cfg.action_period
    return int(round(fps)) if abs(fps - round(fps)) < 1e-9 else fps


def global_state(task: OperatorTask, b: int = 0) -> np.ndarray:
    """All arms' positions and velocities, the consensus, every target and force, and time."""
    cfg, n = task.cfg, task.n
    L = cfg.reach
    x = task.loop.x[b * n : (b + 1) * n] / L
    dx = task.loop.dx[b * n : (b + 1) * n] / 2.0
    parts = [
        x.ravel(),
        dx.ravel(),
        task.consensus()[b] / L,
        task.targets[b].ravel() / L,
        (task.F[b] / cfg.max_force).ravel(),
        [task.steps[b] / cfg.max_agent_steps],
    ]
    return np.clip(np.concatenate(parts), -10.0, 10.0).astype(np.float32)


def render_frame(renderer: Renderer, task: OperatorTask, b: int = 0) -> np.ndarray:
    """Draw world ``b`` of ``task`` (see :mod:`.rendering`); returns the (H, W, 3) uint8 frame."""
    from .rendering import scene_from_task

    return renderer.draw(scene_from_task(task, b))


class RenderMixin:
    """``render()`` and renderer clean-up shared by the ParallelEnv and the Gymnasium env.
    The class provides ``render_mode``, ``config``, ``metadata``, ``task`` and ``_ready()``."""

    _renderer: Renderer | None = None

    def render(self):
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if not self._ready():
            return None
        if self._renderer is None:
            self._renderer = Renderer(self.config.scenario.arms, self.metadata["render_fps"])
        frame = render_frame(self._renderer, self.task)
        if self.render_mode == "human":
            self._renderer.show()  # blits the very surface the frame was read from
            return None
        return frame

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
