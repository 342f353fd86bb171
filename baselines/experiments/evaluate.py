"""Evaluate an operator policy on ``consensus_env/Operator-v0``: return, effort, shift and gain.

    consensus-env evaluate --operator {zero,pd,proportional,trained} --alpha A
        [--controller dynamic|kinematic] [--KI K] [--episodes N] [--seed S]
        [--target paper|random|X,Y] [--duration T] [--model PATH] [--json]

or from Python::

    from baselines.evaluate import evaluate
    result = evaluate("pd", episodes=4, seed=0, alpha=0.05)
    result["mean_shift"], result["gain"]

Episode ``k`` (0-based) is reset with seed ``seed + k``; episodes run several at a time in the
batched vector env (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``), whose
world ``i`` is bit-for-bit a single ``Operator-v0`` env reset with the same seed, so the numbers
do not depend on how many run together.  Without measurement noise and with a fixed target the
episodes are deterministic: every seed gives the same numbers (the standard deviations are 0);
``target="random"`` (or a noisy scenario) makes the seeds matter.

Metrics, per episode, read from the env's ``info`` at the episode's last step:

==================  ===========  ===================================================================
key                 unit         meaning
==================  ===========  ===================================================================
return              -            sum of the rewards
effort_l2           N^2 s        integral of ||F||^2 dt (``info["effort_l2"]``)
effort_l1           N s          integral of ||F|| dt (``info["effort_l1"]``)
final_distance      m            ||c - x_h||, consensus to target (``info["distance"]``)
shift               m            ||c - c(engagement)||, equilibrium shift (``info["shift_norm"]``)
gain                m/(N s^1/2)  shift / sqrt(effort_l2): an empirical manipulability; None if the
                                 operator spent no effort (the zero operator)
==================  ===========  ===================================================================

The result has ``mean_<metric>`` and ``std_<metric>`` (population standard deviation, ddof = 0,
over the episodes) for each metric except the gain, which is ``gain`` (the mean of the defined
per-episode gains, None if there is none) and ``std_gain``; ``gain_episodes`` counts the episodes
with a defined gain.  It also has the settings (``operator``, ``alpha``, ``controller``, ``KI``,
``episodes``, ``seed``, ``target`` and the env's effective ``duration`` etc.), ``statuses`` (one
per episode, "ok", "diverged" or "singular"), ``all_ok`` and ``per_episode`` (the metrics of each
episode with its seed and target).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping

import numpy as np

__all__ = ["evaluate", "run_episodes", "make_operator", "OPERATORS", "METRICS", "MAX_NUM_ENVS", "DEFAULT_ALPHA",
           "PAPER_TARGET", "format_summary", "add_arguments", "run"]

#: Operator names understood by :func:`evaluate` (and ``--operator``).
OPERATORS = ("zero", "pd", "proportional", "trained")
#: Per-episode metrics averaged by :func:`evaluate` (the gain is handled apart: it can be undefined).
METRICS = ("return", "effort_l2", "effort_l1", "final_distance", "shift")
#: Worlds stepped together by one vector env.
MAX_NUM_ENVS = 8
#: The paper's integral gain of Sec. V-A (the env's default).
DEFAULT_ALPHA = 10.0
#: The paper's operator target x_h (Sec. V-B), m.
PAPER_TARGET = (2.6, 0.9)
CONTROLLERS = ("dynamic", "kinematic")

_UNITS = {"return": "", "effort_l2": "N^2 s", "effort_l1": "N s", "final_distance": "m", "shift": "m",
          "gain": "m/(N s^1/2)"}


# --- argument checks -----------------------------------------------------------------------------
def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_real(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _check_int(name: str, value, minimum: int) -> int:
    if not _is_int(value) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_nonneg(name: str, value) -> float:
    if not _is_real(value) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def _check_target(target):
    """``"random"``, ``"paper"`` (the paper's x_h) or an (x, y) pair; the env validates pairs."""
    if isinstance(target, str):
        if target == "paper":
            return PAPER_TARGET
        if target == "random":
            return "random"
        raise ValueError(f"target must be 'random', 'paper' or an (x, y) pair in metres, got {target!r}")
    if isinstance(target, Mapping):
        raise ValueError("target must be 'random', 'paper' or one (x, y) pair (one operator), got a mapping")
    try:
        pair = tuple(float(v) for v in target)
    except (TypeError, ValueError):
        raise ValueError(f"target must be 'random', 'paper' or an (x, y) pair in metres, got {target!r}") from None
    if len(pair) != 2 or not all(math.isfinite(v) for v in pair):
        raise ValueError(f"target must be a finite (x, y) pair in metres, got {target!r}")
    return pair


def _scenario_kwargs(alpha, controller, KI) -> dict:
    alpha = _check_nonneg("alpha", alpha)
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    kwargs = dict(alpha=alpha, controller=controller)
    if KI is not None:
        if controller != "kinematic":
            raise ValueError(f"KI (the PI servo's integral gain) applies only to controller='kinematic', "
                             f"got KI={KI!r} with controller={controller!r}")
        kwargs["KI"] = _check_nonneg("KI", KI)
    return kwargs


def _jsonable(v):
    if v is None or isinstance(v, (bool, str)):
        return v
    if _is_int(v):
        return int(v)
    if _is_real(v):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_jsonable(x) for x in v]
    return repr(v)


# --- operators ----------------------------------------------------------------------------------------
def make_operator(operator, env, *, alpha: float, controller: str, model: str | None = None):
    """The policy ``obs (B, D) -> actions (B, 2)`` named ``operator`` for ``env``, or ``operator``
    itself if it is callable.  ``"trained"`` loads the shipped PPO operator of ``(alpha,
    controller)`` (or the model file ``model``) through :func:`baselines.sb3.trained_policy`;
    raises ImportError if that module or its extra is missing and FileNotFoundError if no model
    matches."""
    if callable(operator):
        if model is not None:
            raise ValueError("model applies only to operator='trained'")
        return operator
    if operator not in OPERATORS:
        raise ValueError(f"operator must be one of {OPERATORS} or a callable obs -> action, got {operator!r}")
    if model is not None and operator != "trained":
        raise ValueError(f"model applies only to operator='trained', got operator={operator!r}")
    if operator == "trained":
        try:
            from baselines.sb3 import trained_policy
        except ImportError as exc:
            raise ImportError(f"operator 'trained' needs baselines.sb3 and the 'train' extra "
                              f"(pip install 'consensus_env[train]'): {exc}") from exc
        return trained_policy(alpha, controller, model)
    from baselines.scripted import make_policy

    return make_policy(operator, env)


def _operator_name(operator) -> str:
    if isinstance(operator, str):
        return operator
    return "callable:" + getattr(operator, "__qualname__", type(operator).__qualname__)


# --- statistics ---------------------------------------------------------------------------------------
def _mean_std(values) -> tuple[float | None, float | None]:
    vals = [v for v in values if v is not None]
    if not vals:
        return None, None
    arr = np.asarray(vals, dtype=np.float64)
    mean, std = float(np.mean(arr)), float(np.std(arr))
    return (mean if math.isfinite(mean) else None), (std if math.isfinite(std) else None)


def episode_gain(shift: float, effort_l2: float) -> float | None:
    """shift / sqrt(effort_l2) (m / (N s^1/2)); None when no effort was spent."""
    if not effort_l2 > 0:
        return None
    g = shift / math.sqrt(effort_l2)
    return g if math.isfinite(g) else None


def summarise(per_episode: list[dict]) -> dict:
    """``mean_<m>``/``std_<m>`` of :data:`METRICS`, ``gain``/``std_gain``/``gain_episodes``."""
    out: dict = {}
    for m in METRICS:
        out[f"mean_{m}"], out[f"std_{m}"] = _mean_std([e[m] for e in per_episode])
    gains = [e["gain"] for e in per_episode if e["gain"] is not None]
    out["gain"], out["std_gain"] = _mean_std(gains)
    out["gain_episodes"] = len(gains)
    return out


# --- the evaluation -----------------------------------------------------------------------------------
def run_episodes(env, policy, seeds: list[int], trajectories: bool = False, bar=None) -> list[dict]:
    """Run one episode in each world of the batched ``Operator-v0`` env ``env`` (world ``i``
    reset with ``seeds[i]``) with ``policy`` (obs (B, D) -> actions (B, 2)); return each
    episode's metrics (see the module doc), and its consensus trajectory if ``trajectories``.
    ``bar``, a tqdm bar, advances by one per live world and agent step."""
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
            raise ValueError(f"the operator returned actions of shape {acts.shape} for observations of shape "
                             f"{np.shape(obs)}; expected ({B}, 2)")
        obs, rewards, _, truncated, info = env.step(acts)
        live = np.flatnonzero(~done)
        for b in live:
            returns[b] += float(rewards[b])
            if trajectories:
                tracks[b]["t"].append(t0 + float(info["time"][b]))
                tracks[b]["consensus"].append(info["consensus"][b].tolist())
            if truncated[b]:
                finals[b] = {k: info[k][b] for k in ("effort_l2", "effort_l1", "distance", "shift_norm", "status",
                                                     "clipped", "time", "max_gap", "target")}
        if bar is not None:
            bar.update(len(live))
        done |= truncated
    episodes = []
    for b, s in enumerate(seeds):
        f = finals[b]
        shift, effort_l2 = float(f["shift_norm"]), float(f["effort_l2"])
        ep = {"seed": int(s), "return": returns[b], "effort_l2": effort_l2, "effort_l1": float(f["effort_l1"]),
              "final_distance": float(f["distance"]), "shift": shift, "gain": episode_gain(shift, effort_l2),
              "status": str(f["status"]), "clipped": int(f["clipped"]), "time": float(f["time"]),
              "max_gap": float(f["max_gap"]), "target": [float(v) for v in f["target"]]}
        if trajectories:
            ep["trajectory"] = tracks[b]
        episodes.append(ep)
    return episodes


def evaluate(operator, *, episodes: int, seed: int, alpha: float = DEFAULT_ALPHA, controller: str = "dynamic",
             KI: float | None = None, target=PAPER_TARGET, num_envs: int | None = None, model: str | None = None,
             trajectories: bool = False, progress: bool = False, **env_kwargs) -> dict:
    """Run ``episodes`` episodes of ``operator`` (seeds ``seed``, ``seed + 1``, ...); return metrics.

    ``operator``: ``"zero"``, ``"pd"``, ``"proportional"``, ``"trained"`` (see
    :func:`make_operator`; ``model`` is its optional model file) or a callable mapping batched
    observations ``(B, D)`` to actions ``(B, 2)``.  ``alpha``, ``controller`` and ``KI`` (the PI
    servo's integral gain, kinematic mode only; None keeps the scenario's 10) set the controller;
    ``target`` is ``(x, y)`` (default: the paper's x_h), ``"paper"`` or ``"random"``;
    ``env_kwargs`` go to the env (e.g. ``duration=20.0``; unknown names raise ValueError).
    ``num_envs``: worlds per vector env (default ``min(episodes, 8)``; it does not change the
    numbers).  ``trajectories=True`` adds each episode's consensus ``{"t": [...], "consensus":
    [[x, y], ...]}`` (absolute time, from engagement) to ``per_episode``.  ``progress`` shows a
    tqdm bar over agent steps.

    Returns a JSON-serialisable dict (no NaN: undefined values are None); see the module doc.
    """
    import gymnasium

    import consensus_env  # noqa: F401 - registers consensus_env/Operator-v0

    episodes = _check_int("episodes", episodes, 1)
    seed = _check_int("seed", seed, 0)
    scen = _scenario_kwargs(alpha, controller, KI)
    tgt = _check_target(target)
    if num_envs is None:
        num_envs = min(episodes, MAX_NUM_ENVS)
    num_envs = _check_int("num_envs", num_envs, 1)
    for reserved in ("num_envs", "vectorization_mode", "render_mode"):
        if reserved in env_kwargs:
            raise ValueError(f"{reserved} is not an env keyword argument of evaluate()")

    policy = None
    per_episode: list[dict] = []
    cfg = None
    bar = None
    try:
        start = 0
        while start < episodes:
            size = min(num_envs, episodes - start)
            env = gymnasium.make_vec("consensus_env/Operator-v0", num_envs=size,
                                     vectorization_mode="vector_entry_point", target=tgt, **scen, **env_kwargs)
            try:
                if policy is None:
                    cfg = env.config
                    policy = make_operator(operator, env, alpha=scen["alpha"], controller=controller, model=model)
                    if progress:
                        from tqdm.auto import tqdm

                        bar = tqdm(total=episodes * cfg.max_agent_steps, desc=f"evaluate {_operator_name(operator)}",
                                   unit="step", file=sys.stderr)
                per_episode += run_episodes(env, policy, [seed + start + i for i in range(size)], trajectories, bar)
            finally:
                env.close()
            start += size
    finally:
        if bar is not None:
            bar.close()

    sc = cfg.scenario
    statuses = [e["status"] for e in per_episode]
    settings = {
        "operator": _operator_name(operator), "alpha": sc.alpha, "controller": sc.controller,
        "KI": _jsonable(sc.KI) if sc.controller == "kinematic" else None,
        "episodes": episodes, "seed": seed, "target": "random" if tgt == "random" else list(tgt),
        "duration": cfg.duration, "engage_time": cfg.engage_time, "action_period": cfg.action_period,
        "max_force": cfg.max_force, "w_track": cfg.w_track, "w_effort": cfg.w_effort,
        "model": model, "env_kwargs": _jsonable(env_kwargs),
    }
    return {**settings, **summarise(per_episode), "units": dict(_UNITS), "statuses": statuses,
            "all_ok": all(s == "ok" for s in statuses), "per_episode": per_episode}


# --- output -------------------------------------------------------------------------------------------
def _f(v, fmt: str = ".4g") -> str:
    return "n/a" if v is None else format(v, fmt)


def format_summary(result: dict) -> str:
    """A readable multi-line summary of an :func:`evaluate` result."""
    r = result
    ki = f", KI = {r['KI']}" if r["controller"] == "kinematic" else ""
    tgt = r["target"] if r["target"] == "random" else f"({r['target'][0]:g}, {r['target'][1]:g}) m"
    lines = [
        f"operator {r['operator']} on the {r['controller']} controller, alpha = {r['alpha']:g}{ki}",
        f"{r['episodes']} episode(s), seeds {r['seed']}..{r['seed'] + r['episodes'] - 1}, target {tgt}, "
        f"{r['duration']:g} s after a {r['engage_time']:g} s warm-up",
    ]
    rows = [("return", "return", ""), ("effort_l2", "effort  int |F|^2 dt", "N^2 s"),
            ("effort_l1", "effort  int |F| dt", "N s"), ("final_distance", "final distance to target", "m"),
            ("shift", "equilibrium shift", "m")]
    for key, label, unit in rows:
        lines.append(f"  {label:<26} {_f(r['mean_' + key]):>10} +- {_f(r['std_' + key]):<10} {unit}")
    lines.append(f"  {'gain  shift/sqrt(effort)':<26} {_f(r['gain']):>10} +- {_f(r['std_gain']):<10} m/(N s^1/2)"
                 + ("" if r["gain_episodes"] == r["episodes"] else f"  ({r['gain_episodes']} episode(s) with effort)"))
    counts = {s: r["statuses"].count(s) for s in dict.fromkeys(r["statuses"])}
    lines.append("  status: " + ", ".join(f"{s} x{n}" for s, n in counts.items()))
    return "\n".join(lines)


# --- command line -------------------------------------------------------------------------------------
def _arg_number(name: str, *, positive: bool):
    """argparse type: a finite number, > 0 if ``positive`` else >= 0."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(v) or v < 0 or (positive and v == 0):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number {'> 0' if positive else '>= 0'}, "
                                             f"got {text!r}")
        return v
    return parse


def _arg_nonneg(name: str):
    return _arg_number(name, positive=False)


def _arg_positive(name: str):
    return _arg_number(name, positive=True)


def _arg_int(name: str, minimum: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be >= {minimum}, got {text!r}")
        return v
    return parse


def _arg_target(text: str):
    if text in ("random", "paper"):
        return text
    parts = text.split(",")
    try:
        pair = tuple(float(p) for p in parts)
    except ValueError:
        pair = ()
    if len(pair) != 2 or not all(math.isfinite(v) for v in pair):
        raise argparse.ArgumentTypeError(f"target must be 'random', 'paper' or X,Y in metres, got {text!r}")
    return pair


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``consensus-env evaluate``."""
    parser.add_argument("--operator", required=True, choices=OPERATORS, help="the operator policy")
    parser.add_argument("--alpha", required=True, type=_arg_nonneg("--alpha"),
                        help="integral gain of eq. (6); 1/alpha is the manipulability index")
    parser.add_argument("--controller", choices=CONTROLLERS, default="dynamic", help="embedded controller")
    parser.add_argument("--KI", type=_arg_nonneg("--KI"), default=None,
                        help="PI servo integral gain (kinematic controller only; default 10)")
    parser.add_argument("--episodes", type=_arg_int("--episodes", 1), default=10, help="episodes (default 10)")
    parser.add_argument("--seed", type=_arg_int("--seed", 0), default=0,
                        help="seed of the first episode; episode k uses seed + k (default 0)")
    parser.add_argument("--target", type=_arg_target, default="paper",
                        help="'paper' (x_h = (2.6, 0.9), default), 'random' (one per episode) or X,Y in metres")
    parser.add_argument("--duration", type=_arg_positive("--duration"), default=None,
                        help="episode length after the warm-up, s (default: the env's 30)")
    parser.add_argument("--model", metavar="PATH", default=None,
                        help="model file for --operator trained (default: the shipped one; SB3 files are pickles: "
                             "load only files you trust)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def run(args: argparse.Namespace) -> int:
    """Evaluate; print the JSON object (``--json``) or a summary.  Exit 2 on a usage problem."""
    prog = "consensus-env evaluate"
    env_kwargs = {} if args.duration is None else {"duration": args.duration}
    try:
        result = evaluate(args.operator, episodes=args.episodes, seed=args.seed, alpha=args.alpha,
                          controller=args.controller, KI=args.KI, target=args.target, model=args.model,
                          progress=not args.no_progress, **env_kwargs)
    except ImportError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        print(f"{prog}: no trained operator for alpha={args.alpha:g}, controller={args.controller!r}: {exc}",
              file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result, allow_nan=False))
    else:
        print(format_summary(result))
    return 0 if result["all_ok"] else 1
