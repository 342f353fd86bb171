"""The rollouts of :func:`~baselines.experiments.evaluate.evaluate`: one episode per seed in the
batched single-operator vector env or in the PettingZoo env, each episode's metrics read from the
env's ``info`` at its last step, and the gain-certificate ratios of re-run episodes.  Everything
here is re-exported by :mod:`baselines.experiments.evaluate`.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping

import numpy as np

from consensus_env import STATUSES
from consensus_env.envs import GYM_ID

from ..policies import registry
from .statistics import episode_gain

__all__ = ["run_episodes", "run_parallel_episodes", "certificate_ratios", "deterministic_episodes"]

#: info keys read at an episode's last step (``failed`` and ``failure_price`` where the env has them).
_FINAL_KEYS = ("effort_l2", "effort_l1", "distance", "shift_norm", "status", "clipped", "time", "max_gap", "target")


def deterministic_episodes(config, policy) -> bool:
    """Whether every seed provably gives the same episode in an env of the operator-task config
    ``config`` with ``policy``: the one rule of what a seed can change.  A reset's seed reaches an
    episode through the measurement noise (``scenario.noise`` with a sigma above 0), a random
    target (``target="random"``, or an agent's), a network whose link process draws (jitter,
    packet loss, random switching: ``scenario.network.is_random``) and the operator's own draws
    (:func:`baselines.policies.registry.deterministic_operator`: a policy that declares
    ``deterministic``; a human model only with its noise off).  Without all four the plant, the
    controller and the warm-up are deterministic functions of the scenario, so the episode is the
    same bit for bit whatever the seed; with any of them (or an operator that does not declare
    itself deterministic) this is False and every seed must run."""
    sc = config.scenario
    if sc.noise is not None and any(float(s) > 0.0 for s in sc.noise):
        return False
    target = config.target
    if target == "random" or (isinstance(target, Mapping) and "random" in target.values()):
        return False
    if sc.network.is_random:
        return False
    return registry.deterministic_operator(policy)


def _ended_info(info: dict, b: int) -> dict:
    """The batched info that holds world ``b``'s last step: the ended episode's own
    (``final_info``) when the vector env reset the world within the same step, else ``info``."""
    if "final_info" in info and bool(np.asarray(info.get("_final_info", ()))[b : b + 1].any()):
        return info["final_info"]
    return info


def _world_info(info: dict, b: int) -> dict:
    """World ``b``'s metrics at the step its episode ended."""
    src = _ended_info(info, b)
    out = {k: src[k][b] for k in _FINAL_KEYS}
    for k in ("failed", "failure_price"):
        if k in src and bool(src.get("_" + k, np.ones(b + 1, dtype=bool))[b]):
            out[k] = src[k][b]
    return out


def _episode_record(seed: int, ret: float, f: dict) -> dict:
    shift, effort_l2 = float(f["shift_norm"]), float(f["effort_l2"])
    status = str(f["status"])
    failed = bool(f["failed"]) if "failed" in f else status != "ok"
    price = f.get("failure_price")
    target = f["target"]
    return {
        "seed": int(seed),
        "return": float(ret),
        "effort_l2": effort_l2,
        "effort_l1": float(f["effort_l1"]),
        "final_distance": float(f["distance"]),
        "shift": shift,
        "gain": episode_gain(shift, effort_l2),
        "failed": failed,
        "failure_price": None if price is None else float(price),
        "status": status,
        "clipped": int(f["clipped"]),
        "time": float(f["time"]),
        "max_gap": float(f["max_gap"]),
        "target": (
            {a: [float(v) for v in t] for a, t in target.items()}
            if isinstance(target, Mapping)
            else [float(v) for v in target]
        ),
    }


def run_episodes(env, policy, seeds: list[int], trajectories: bool = False, bar=None) -> list[dict]:
    """Run one episode in each world of the batched single-operator vector env ``env`` (world
    ``i`` reset with ``seeds[i]``) with ``policy`` (obs (B, D) -> actions (B, 2)); return each
    episode's metrics (see :mod:`baselines.experiments.evaluate`), and its consensus trajectory if ``trajectories``.
    A world's episode ends at its first step that is terminated or truncated; its later steps
    (the vector env's autoreset) are not counted.  ``bar``, a tqdm bar, advances by one per live
    world and agent step."""
    B = env.num_envs
    obs, info = env.reset(seed=seeds)
    done = np.zeros(B, dtype=bool)
    returns = [0.0] * B
    finals: list[dict | None] = [None] * B
    cfg = env.config
    t0 = cfg.engage_time
    tracks = [dict(t=[t0], consensus=[info["consensus"][b].tolist()]) for b in range(B)] if trajectories else None
    while not done.all():
        acts = np.asarray(policy(obs))
        if acts.shape != (B, 2):
            raise ValueError(
                f"the operator returned actions of shape {acts.shape} for observations of shape "
                f"{np.shape(obs)}; expected ({B}, 2)"
            )
        obs, rewards, terminated, truncated, info = env.step(acts)
        ended = np.asarray(terminated, dtype=bool) | np.asarray(truncated, dtype=bool)
        live = np.flatnonzero(~done)
        for b in live:
            returns[b] += float(rewards[b])
            if ended[b]:
                finals[b] = _world_info(info, b)
            if trajectories:
                src = _ended_info(info, b) if ended[b] else info
                tracks[b]["t"].append(t0 + float(src["time"][b]))
                tracks[b]["consensus"].append(np.asarray(src["consensus"][b]).tolist())
        if bar is not None:
            bar.update(len(live))
        done |= ended
    episodes = []
    for b, s in enumerate(seeds):
        ep = _episode_record(s, returns[b], finals[b])
        if trajectories:
            ep["trajectory"] = tracks[b]
        episodes.append(ep)
    return episodes


def run_parallel_episodes(env, policy, seeds: list[int], bar=None) -> list[dict]:
    """Run one episode per seed of the PettingZoo ParallelEnv ``env``, every agent acting through
    ``policy`` (obs (A, D) -> actions (A, 2)); an episode's return, efforts and final distance
    are the means over its agents (``clipped`` and ``max_gap`` the largest), its target the
    agents' targets.  An agent's episode ends when
    it is terminated or truncated (all agents end together in ``consensus_env.parallel_env``)."""
    episodes = []
    for s in seeds:
        obs, _ = env.reset(seed=int(s))
        registry.reset_operator(policy, int(s))
        agents = list(env.agents)
        ret = np.zeros(len(agents))
        ended = dict.fromkeys(agents, False)
        last: dict = {}
        while not all(ended.values()):
            live = [a for a in agents if not ended[a]]
            acts = np.asarray(policy(np.stack([obs[a] for a in live])), dtype=np.float32)
            if acts.shape != (len(live), 2):
                raise ValueError(
                    f"the operator returned actions of shape {acts.shape} for {len(live)} agents; "
                    f"expected ({len(live)}, 2)"
                )
            obs, rew, term, trunc, info = env.step({a: acts[i] for i, a in enumerate(live)})
            for a in live:
                ret[agents.index(a)] += float(rew[a])
                if term[a] or trunc[a]:
                    ended[a] = True
                    last[a] = info[a]
            if bar is not None:
                bar.update(1)
        f = {k: float(np.mean([last[a][k] for a in agents])) for k in ("effort_l2", "effort_l1", "distance")}
        f.update(
            clipped=max(int(last[a]["clipped"]) for a in agents), max_gap=max(float(last[a]["max_gap"]) for a in agents)
        )
        first = last[agents[0]]
        codes = [int(last[a]["status_code"]) for a in agents]  # the PettingZoo env's infos: numbers only
        f.update(
            shift_norm=first["shift_norm"],
            status=STATUSES[next((c for c in codes if STATUSES[c] != "ok"), codes[0])],
            time=first["time"],
            target={a: last[a]["target"] for a in agents},
        )
        if any("failed" in last[a] for a in agents):
            f["failed"] = any(bool(last[a].get("failed", False)) for a in agents)
        if any("failure_price" in last[a] for a in agents):
            f["failure_price"] = float(np.mean([last[a].get("failure_price", 0.0) for a in agents]))
        episodes.append(_episode_record(s, float(ret.mean()), f))
    return episodes


def certificate_ratios(policy, seeds, **env_kwargs) -> list[float | None]:
    """Per seed, the worst gain-certificate ratio measured / bound of the episode
    (:func:`consensus_env.certificates.gains` on the operated arm, over the rows whose
    assumptions the run meets; None if it meets none; an infinite ratio, a violated inequality, is
    returned as ``sys.float_info.max``): the (deterministic) episode is re-run in
    a single env with a :class:`~consensus_env.simulation.Recorder` on its closed loop from the
    engagement on.  A ratio above 1 is a bug in the controller or in a bound."""
    import gymnasium

    from consensus_env.certificates import gains, worst_ratio
    from consensus_env.envs import episode_trajectory

    out = []
    for s in seeds:
        env = gymnasium.make(GYM_ID, **env_kwargs)
        try:
            traj = episode_trajectory(env, policy, seed=s)
        finally:
            env.close()
        worst = worst_ratio(gains(traj)) if len(traj.t) >= 3 else None
        # an infinite ratio is a violated inequality (output beyond the bias with no input):
        # kept visible as the largest float, which JSON can store and every check sees above 1
        out.append(worst if worst is None or math.isfinite(worst) else sys.float_info.max)
    return out
