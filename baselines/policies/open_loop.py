"""Open-loop operators: a force sequence in time, replayed as a policy.

With a fixed target and no measurement noise every episode of the operator env is the same
deterministic system, so a force sequence F(t) is as good as any feedback law on it;
:func:`baselines.experiments.optimal.optimise` searches for the best one and
:class:`OpenLoopPolicy` replays it, so that :func:`baselines.experiments.evaluate.evaluate` and
``consensus-env evaluate`` can score it like any other operator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from consensus_env.envs.core import OBS

from ..arguments import check_number

__all__ = ["OpenLoopPolicy", "ELAPSED"]

#: Index of the elapsed-fraction entry of an operator observation (the env's layout).
ELAPSED = OBS.ELAPSED


@dataclass(frozen=True)
class OpenLoopPolicy:
    """Replays ``forces`` (T, 2) in newtons, one row per agent step, as a policy: the step is
    read from the observation's elapsed-fraction entry, the action is F / max_force (clipped)."""

    forces: np.ndarray
    max_force: float

    def __post_init__(self):
        F = np.asarray(self.forces, dtype=np.float64)
        if F.ndim != 2 or F.shape[1] != 2 or len(F) < 1 or not np.all(np.isfinite(F)):
            raise ValueError(f"forces must be a finite (T, 2) array, got shape {F.shape}")
        object.__setattr__(self, "max_force", check_number("max_force", self.max_force, positive=True))
        object.__setattr__(self, "forces", F)

    def __call__(self, obs):
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape[-1] <= ELAPSED:
            raise ValueError(f"obs must have at least {ELAPSED + 1} entries, got shape {obs.shape}")
        T = len(self.forces)
        steps = obs[..., ELAPSED] * T
        k = np.rint(steps)
        tol = min(0.25, max(1e-3, 8 * T * 2.0**-24))  # the env's fraction is float32
        if np.any(np.abs(steps - k) > tol) or np.any(k > T - 1) or np.any(k < 0):
            raise ValueError(
                f"the observation's elapsed fraction does not fall on one of the {T} steps of this "
                f"sequence: the env's episode length differs from the optimised one"
            )
        k = k.astype(np.int64)
        return np.clip(self.forces[k] / self.max_force, -1.0, 1.0).astype(np.float32)
