"""Scripted operators: policies that map an operator observation to an action.

Each policy is built for an env's settings (``policy = PDPolicy.for_env(env)``) and called as
``action = policy(obs)``; observations are those of ``consensus_env`` operator envs (local or
network; only the local entries of the layout ``consensus_env.envs.core.OBS`` are read), actions are normalised forces in [-1, 1]^2 (the
env multiplies by ``max_force`` and clips).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from consensus_env.envs.core import OBS, VEL_SCALE

__all__ = [
    "ZeroPolicy",
    "PDPolicy",
    "ProportionalPolicy",
    "SCRIPTED",
    "make_policy",
    "config_of",
    "base_policy",
    "base_record",
]


def config_of(env):
    """The operator-task config of an env (Gymnasium, vector or PettingZoo, wrapped or not)."""
    for obj in (env, getattr(env, "unwrapped", None), getattr(env, "env", None)):
        cfg = getattr(obj, "config", None)
        if cfg is not None:
            return cfg
    aec = getattr(env, "unwrapped", env)
    par = getattr(aec, "env", None)
    if par is not None and getattr(par, "config", None) is not None:
        return par.config
    raise ValueError(f"cannot find the operator task config of {env!r}")


@dataclass(frozen=True)
class _Scaled:
    """Conversions between normalised observations/actions and SI units."""

    reach: float  # m per unit of position observation
    max_force: float  # N per unit of action

    #: A memoryless law of the observation: no draws (``baselines.policies.registry.deterministic_operator``).
    deterministic = True

    @classmethod
    def for_env(cls, env, **kwargs):
        cfg = config_of(env)
        return cls(reach=cfg.reach, max_force=cfg.max_force, **kwargs)

    def _parts(self, obs):
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape[-1] < OBS.LOCAL_SIZE:
            raise ValueError(f"obs must have at least {OBS.LOCAL_SIZE} entries, got shape {obs.shape}")
        own = obs[..., OBS.OWN_POSITION] * self.reach  # x - x_h (m)
        vel = obs[..., OBS.OWN_VELOCITY] * VEL_SCALE  # x' (m/s)
        cons = obs[..., OBS.CONSENSUS] * self.reach  # c - x_h (m)
        return own, vel, cons

    def _action(self, F):
        return np.clip(F / self.max_force, -1.0, 1.0).astype(np.float32)


@dataclass(frozen=True)
class ZeroPolicy(_Scaled):
    """No force at all: the network's own consensus (the baseline every operator is compared with)."""

    def __call__(self, obs):
        obs = np.asarray(obs)
        return np.zeros(obs.shape[:-1] + (2,), dtype=np.float32)


@dataclass(frozen=True)
class PDPolicy(_Scaled):
    """The paper's human (Sec. V-B): ``F = -kd x' - kp (x - x_h)``, clipped by the env."""

    kd: float = 15.0
    kp: float = 30.0

    def force(self, obs):
        """The unclipped PD force ``-kd x' - kp (x - x_h)`` (N) of ``obs`` (``(..., D)``)."""
        own, vel, _ = self._parts(obs)
        return -self.kd * vel - self.kp * own

    def __call__(self, obs):
        return self._action(self.force(obs))


@dataclass(frozen=True)
class ProportionalPolicy(_Scaled):
    """Pushes the *consensus* toward the target: ``F = -kp (c - x_h) - kd x'``.

    At alpha = 0 the force then vanishes exactly when the network's consensus reaches the
    target, instead of when the pushed arm does."""

    kd: float = 15.0
    kp: float = 30.0

    def __call__(self, obs):
        _, vel, cons = self._parts(obs)
        return self._action(-self.kd * vel - self.kp * cons)


SCRIPTED = {"zero": ZeroPolicy, "pd": PDPolicy, "proportional": ProportionalPolicy}


def make_policy(name: str, env, **kwargs):
    """A scripted policy by name (``zero``, ``pd``, ``proportional``) for ``env``."""
    if name not in SCRIPTED:
        raise ValueError(f"unknown scripted operator {name!r}; choose from {sorted(SCRIPTED)}")
    return SCRIPTED[name].for_env(env, **kwargs)


def base_policy(spec: dict | None):
    """The scripted policy a residual model's actions are added to, rebuilt from its record in
    the model's metadata (``{"name": "pd", "reach": ..., "max_force": ..., "kd": ..., "kp": ...}``,
    the :class:`PDPolicy` fields); None (a plain model) gives None."""
    if spec is None:
        return None
    if not isinstance(spec, dict) or spec.get("name") not in SCRIPTED or spec.get("name") == "zero":
        raise ValueError(f"a residual model's base must name a scripted operator, got {spec!r}")
    try:
        return SCRIPTED[spec["name"]](**{k: float(v) for k, v in spec.items() if k != "name"})
    except (TypeError, ValueError):
        raise ValueError(f"a residual model's base has unknown or non-numeric fields: {spec!r}") from None


def base_record(base) -> dict | None:
    """The metadata record of a base policy (the inverse of :func:`base_policy`)."""
    if base is None:
        return None
    name = next((k for k, v in SCRIPTED.items() if type(base) is v), None)
    if name is None or name == "zero":
        raise ValueError(f"base must be a scripted PD or proportional policy, got {base!r}")
    return {"name": name, **{k: float(v) for k, v in asdict(base).items()}}
