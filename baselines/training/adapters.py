"""The operator envs as stable-baselines3 VecEnvs.

* :class:`GymVectorVecEnv`: the batched Gymnasium vector env of the single-operator env, all
  worlds stepping through one vectorised controller (:func:`make_vec_env`).
* :class:`ParallelVecEnv`: copies of the PettingZoo ParallelEnv with parameter sharing, one SB3
  env slot per agent and copy (:func:`make_shared_vec_env`).

Episode ends follow Gymnasium's words, which SB3 reads through ``info["TimeLimit.truncated"]``:
an episode *terminated* by a closed-loop failure is absorbing (its last reward carries the
env's failure price; SB3 does not bootstrap), one *truncated* by the time limit is bootstrapped
from ``info["terminal_observation"]``.  Only the world (or copy) whose episode ended restarts;
the others carry on.  Importing this module imports stable-baselines3 (and torch).
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from consensus_env.envs import GYM_ID

__all__ = [
    "SlotVecEnv",
    "GymVectorVecEnv",
    "ParallelVecEnv",
    "ResidualVecEnv",
    "make_vec_env",
    "make_shared_vec_env",
]


def _item(v):
    """A world's entry of a batched info as the single env gives it (numpy scalars as Python's)."""
    return v.item() if isinstance(v, np.generic) else v


class SlotVecEnv(VecEnv):
    """SB3 VecEnv whose env slots all share one observation and action space.  Subclasses
    implement ``reset`` and ``step_wait``; this base keeps episode statistics (the
    ``info["episode"]`` SB3's logger reads) and answers attribute queries."""

    render_mode = None

    def __init__(self, num_envs, observation_space, action_space):
        super().__init__(num_envs, observation_space, action_space)
        self._returns = np.zeros(num_envs)
        self._lengths = np.zeros(num_envs, dtype=np.int64)
        self._t0 = time.perf_counter()
        self._actions = None

    def step_async(self, actions):
        self._actions = np.asarray(actions)

    def _account(self, rewards, slots=slice(None)):
        self._returns[slots] += rewards
        self._lengths[slots] += 1

    def _episode_end(self, slot, info, terminal_obs, terminated: bool, truncated: bool):
        """Mark ``info`` as the end of slot ``slot``'s episode: SB3 bootstraps from
        ``terminal_obs`` only when the time limit cut it (truncated and not terminated)."""
        info["terminal_observation"] = terminal_obs
        info["TimeLimit.truncated"] = bool(truncated and not terminated)
        info["episode"] = {
            "r": float(self._returns[slot]),
            "l": int(self._lengths[slot]),
            "t": round(time.perf_counter() - self._t0, 6),
        }
        self._returns[slot] = 0.0
        self._lengths[slot] = 0

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        raise AttributeError(f"{type(self).__name__} does not set attributes of its env slots ({attr_name!r})")

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        raise AttributeError(f"{type(self).__name__} does not call methods of its env slots ({method_name!r})")

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]


class GymVectorVecEnv(SlotVecEnv):
    """A Gymnasium vector env in ``AutoresetMode.SAME_STEP`` as an SB3 VecEnv.  SB3 expects a
    finished slot to restart within the same step, which is SAME_STEP's contract: a world whose
    episode ends is reset at once and alone (the step returns its new first observation), and
    its ended episode's last observation and info come from ``info["final_obs"]`` and
    ``info["final_info"]``."""

    def __init__(self, venv):
        mode = getattr(venv, "metadata", {}).get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                f"GymVectorVecEnv needs a vector env with autoreset_mode=AutoresetMode.SAME_STEP, "
                f"got autoreset_mode={mode!r}"
            )
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    def reset(self):
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, _ = self.venv.reset(seed=seeds)
        self._reset_seeds()
        self._reset_options()
        self._returns[:] = 0.0
        self._lengths[:] = 0
        return obs

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        self._account(rewards)
        dones = np.asarray(terminated, dtype=bool) | np.asarray(truncated, dtype=bool)
        infos = [{} for _ in range(self.num_envs)]
        if dones.any():
            final_info, final_obs = info["final_info"], info["final_obs"]
            for b in np.flatnonzero(dones):
                infos[b] = {
                    k: _item(v[b])
                    for k, v in final_info.items()
                    if not k.startswith("_") and final_info.get("_" + k, np.ones(self.num_envs, bool))[b]
                }
                self._episode_end(b, infos[b], np.asarray(final_obs[b]), bool(terminated[b]), bool(truncated[b]))
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    def close(self):
        self.venv.close()


class ParallelVecEnv(SlotVecEnv):
    """Copies of a PettingZoo ParallelEnv as one SB3 VecEnv with parameter sharing: slot
    ``m * A + i`` is agent ``i`` of copy ``m``.  All agents need the same spaces and must end
    their episodes together (true of ``consensus_env.parallel_env``: a failure terminates every
    agent, the time limit truncates every agent); a finished copy is reset at once, copy ``m``
    with the seed SB3 gives its first slot."""

    def __init__(self, envs):
        self.envs = list(envs)
        if not self.envs:
            raise ValueError("ParallelVecEnv needs at least one env copy")
        self.agents = list(self.envs[0].possible_agents)
        obs_space = self.envs[0].observation_space(self.agents[0])
        act_space = self.envs[0].action_space(self.agents[0])
        for env in self.envs:
            if list(env.possible_agents) != self.agents:
                raise ValueError("every env copy must have the same possible_agents")
            for a in self.agents:
                if env.observation_space(a) != obs_space or env.action_space(a) != act_space:
                    raise ValueError(f"parameter sharing needs equal spaces for every agent; {a!r} differs")
        super().__init__(len(self.envs) * len(self.agents), obs_space, act_space)
        self._obs = np.zeros((self.num_envs,) + obs_space.shape, dtype=obs_space.dtype)

    def reset(self):
        A = len(self.agents)
        for m, env in enumerate(self.envs):
            opts = self._options[m * A] or None
            obs, _ = env.reset(seed=self._seeds[m * A], options=opts)
            self._obs[m * A : (m + 1) * A] = [obs[a] for a in self.agents]
        self._reset_seeds()
        self._reset_options()
        self._returns[:] = 0.0
        self._lengths[:] = 0
        return self._obs.copy()

    def step_wait(self):
        A = len(self.agents)
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos = [{} for _ in range(self.num_envs)]
        for m, env in enumerate(self.envs):
            acts = {a: self._actions[m * A + i] for i, a in enumerate(self.agents)}
            obs, rew, term, trunc, info = env.step(acts)
            sl = slice(m * A, (m + 1) * A)
            rewards[sl] = [rew[a] for a in self.agents]
            self._obs[sl] = [obs[a] for a in self.agents]
            self._account(rewards[sl], sl)
            ended = [bool(term[a] or trunc[a]) for a in self.agents]
            if any(ended) != (not env.agents) or (any(ended) and not all(ended)):
                raise RuntimeError("ParallelVecEnv needs all agents of a copy to end their episodes together")
            if any(ended):
                dones[sl] = True
                for i, a in enumerate(self.agents):
                    infos[m * A + i] = dict(info[a])
                    self._episode_end(m * A + i, infos[m * A + i], obs[a].copy(), bool(term[a]), bool(trunc[a]))
                obs, _ = env.reset()
                self._obs[sl] = [obs[a] for a in self.agents]
        return self._obs.copy(), rewards, dones, infos

    def close(self):
        for env in self.envs:
            env.close()


class ResidualVecEnv(VecEnvWrapper):
    """The learner's actions as a correction of a base operator: the env receives
    ``clip(clip(a, -1, 1) + base(obs), -1, 1)``, ``obs`` being the observation the action
    answers (a restarted slot's first one).  With a zero action the operator is the base
    (e.g. the paper's PD human), so a run starts from it.  What the trained model then does
    as an operator is :func:`baselines.policies.trained.operator_actions` with the same base."""

    def __init__(self, venv: VecEnv, base):
        super().__init__(venv)
        self.base = base
        self._obs = None

    def reset(self):
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions):
        a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0) + self.base(self._obs)
        self.venv.step_async(np.clip(a, -1.0, 1.0).astype(np.float32))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self._obs = obs
        return obs, rewards, dones, infos


def make_vec_env(n_envs: int, **env_kwargs) -> GymVectorVecEnv:
    """``n_envs`` worlds of the single-operator env (one batched Gymnasium vector env in
    ``AutoresetMode.SAME_STEP``) as an SB3 VecEnv."""
    import gymnasium

    import consensus_env  # noqa: F401  (registers the env)

    venv = gymnasium.make_vec(
        GYM_ID,
        num_envs=n_envs,
        vectorization_mode="vector_entry_point",
        autoreset_mode=AutoresetMode.SAME_STEP,
        **env_kwargs,
    )
    return GymVectorVecEnv(venv)


def make_shared_vec_env(operators: Mapping, n_envs: int, **env_kwargs) -> ParallelVecEnv:
    """``n_envs`` copies of ``consensus_env.parallel_env(operators=...)`` as one SB3 VecEnv with
    ``n_envs * len(operators)`` slots: one shared policy acts for every agent (parameter sharing)."""
    import consensus_env

    return ParallelVecEnv([consensus_env.parallel_env(operators=dict(operators), **env_kwargs) for _ in range(n_envs)])
