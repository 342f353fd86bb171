"""The training callback: held-out evaluations (the learning curve) and a progress bar.

Each evaluation is :func:`baselines.experiments.evaluate.evaluate` of the deterministic policy
on the run's held-out seeds, the same function (and result) as ``consensus-env evaluate`` and the
PD reference.  Importing this module imports stable-baselines3 (and torch).
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from ..policies.trained import operator_actions
from .config import CSV_COLUMNS, TrainConfig, curve_row, evaluate_policy

__all__ = ["TrainingCallback", "CSV_COLUMNS", "evaluate_policy"]


class TrainingCallback(BaseCallback):
    """Evaluates on the held-out seeds before training, whenever another ``cfg.eval_every``
    timesteps have been trained on (at the start of a rollout, i.e. after the update on the
    previous one) and at the end; hands the rows to ``on_eval``; advances a tqdm progress bar.
    ``transform_obs`` maps env observations to the policy's input (the observation
    normalisation of the training env, if any)."""

    def __init__(
        self,
        cfg: TrainConfig,
        on_eval: Callable,
        progress: bool,
        transform_obs: Callable | None = None,
        base: Callable | None = None,
    ):
        super().__init__(verbose=0)
        self.base = base
        self.cfg, self.on_eval, self.progress = cfg, on_eval, progress
        self.transform_obs = transform_obs
        self.every, self.total = cfg.eval_every, cfg.timesteps
        self.rows: list[dict] = []
        self._next = self.every
        self._bar = None
        self._shown = 0

    def _policy(self, obs):
        return operator_actions(self.model, obs, self.base, self.transform_obs)

    def _evaluate(self):
        t = int(self.num_timesteps)
        if self.rows and self.rows[-1]["timesteps"] == t:
            return
        summary = evaluate_policy(self._policy, self.cfg)
        recent = [ep["r"] for ep in self.model.ep_info_buffer or ()]
        train_return = float(np.mean(recent)) if recent else float("nan")
        self.rows.append(curve_row(t, summary, train_return))
        self.on_eval(self.rows)
        if self._bar is not None:
            self._bar.set_postfix(
                eval_return=f"{summary['mean_return']:.3f}", effort=f"{summary['mean_effort_l2']:.0f}", refresh=False
            )

    def _on_training_start(self):
        if self.progress:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, unit="step", desc="train", dynamic_ncols=True, file=sys.stderr)
        self._evaluate()

    def _on_rollout_start(self):
        if self.num_timesteps >= self._next:
            self._evaluate()
            while self._next <= self.num_timesteps:
                self._next += self.every

    def _on_step(self):
        if self._bar is not None:
            self._bar.update(int(self.num_timesteps) - self._shown)
            self._shown = int(self.num_timesteps)
        return True

    def _on_training_end(self):
        self._evaluate()
        if self._bar is not None:
            self._bar.close()
