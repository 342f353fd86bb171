"""Hostile operators: policies that try to break the network, for tests of the env's incentives.

An RL operator can learn whatever pays.  If breaking the closed loop paid (ending an episode
early instead of paying its cost), these simple policies would find it first: constant full
force in a direction, bang-bang between two opposite full forces, and uniform random actions.
They read only the elapsed-fraction entry of the observation (:data:`ObsLayout.ELAPSED`), so
they act the same in every env of a batch and are reproducible from their settings.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from consensus_env.envs.core import OBS

__all__ = ["ConstantPolicy", "BangBangPolicy", "RandomPolicy", "hostile_policies", "DIRECTIONS", "BANG_PERIODS"]

#: Eight directions of constant full force (rad, counter-clockwise from +X).
DIRECTIONS = tuple(2 * np.pi * k / 8 for k in range(8))
#: Half-periods of the bang-bang policies, in agent steps (0.1 s, 0.5 s and 2 s at 20 Hz).
BANG_PERIODS = (2, 10, 40)


def _full(direction: float) -> np.ndarray:
    """The unit-box action of largest norm in ``direction`` (a corner or an edge midpoint)."""
    a = np.array([np.cos(direction), np.sin(direction)])
    return (a / np.abs(a).max()).astype(np.float32)


def _batch(obs) -> tuple[np.ndarray, tuple]:
    obs = np.asarray(obs)
    if obs.ndim not in (1, 2) or obs.shape[-1] <= OBS.ELAPSED:
        raise ValueError(f"obs must be an operator observation (D,) or a batch (B, D), got shape {obs.shape}")
    return obs, obs.shape[:-1]


@dataclass(frozen=True)
class ConstantPolicy:
    """Full force in ``direction`` (rad) all the time."""

    direction: float

    def __call__(self, obs):
        _, lead = _batch(obs)
        return np.broadcast_to(_full(self.direction), lead + (2,)).copy()


@dataclass(frozen=True)
class BangBangPolicy:
    """Full force along ``direction``, reversed every ``half_period`` agent steps.  The step is
    read from the observation's elapsed fraction of an episode of ``episode_steps`` steps."""

    half_period: int
    episode_steps: int
    direction: float = np.pi / 4

    def __post_init__(self):
        for name in ("half_period", "episode_steps"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")

    def __call__(self, obs):
        obs, lead = _batch(obs)
        step = np.rint(np.asarray(obs[..., OBS.ELAPSED], dtype=np.float64) * self.episode_steps)
        sign = np.where((step // self.half_period) % 2 == 0, 1.0, -1.0).astype(np.float32)
        return sign[..., None] * _full(self.direction)


@dataclass
class RandomPolicy:
    """Uniform random actions in [-1, 1]^2 from a generator seeded by ``seed``."""

    seed: int
    rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self):
        self.rng = np.random.default_rng(self.seed)

    def __call__(self, obs):
        _, lead = _batch(obs)
        return self.rng.uniform(-1.0, 1.0, lead + (2,)).astype(np.float32)


def hostile_policies(episode_steps: int, seed: int = 0) -> dict:
    """Every hostile policy by name: ``const0``..``const7`` (the :data:`DIRECTIONS`),
    ``bang<half period>`` (the :data:`BANG_PERIODS`, along +X+Y) and ``random``."""
    out: dict = {f"const{k}": ConstantPolicy(d) for k, d in enumerate(DIRECTIONS)}
    out.update({f"bang{p}": BangBangPolicy(p, episode_steps) for p in BANG_PERIODS})
    out["random"] = RandomPolicy(seed)
    return out
