"""Evaluate an operator policy on the operator envs: return, effort, shift, gain and failures.

    consensus-env evaluate --operator {zero,pd,proportional,trained,cmaes,ppo,sac,delayed_pd,crossover,
                                       impedance,recording:DIR,human:FILE} --alpha A
        [--controller dynamic|kinematic] [--KI K] [--plant pymunk|analytic] [--episodes N] [--seed S]
        [--target paper|random|X,Y] [--duration T] [--model PATH | --algo cmaes|ppo|sac]
        [--out FILE.json] [--json]
        [--record DIR] [--video DIR] [--against OPERATOR]

or from Python::

    from baselines.experiments.evaluate import evaluate, paired_difference
    result = evaluate("pd", episodes=4, seed=0, alpha=0.05)
    result["mean_shift"], result["ci95_shift"], result["gain"]
    trained = evaluate("trained", episodes=4, seed=0, alpha=0.05)
    paired_difference(trained, result)["metrics"]["return"]  # mean, std, ci95, n, better, ...

:func:`evaluate` is the one evaluation of the package: the command line, the benchmark's cells
and the training runs' learning curves (held-out seeds, the PD reference) all call it and get
the result described below.

Episodes.  ``episodes`` and ``seed`` run seeds ``seed, seed + 1, ...``; ``seeds`` names them
instead.  One operator (``operators`` None): episodes run several at a time in the batched
vector env (``gymnasium.make_vec(GYM_ID, ..., vectorization_mode="vector_entry_point")``), whose
world ``i`` is bit-for-bit a single env reset with the same seed, so the numbers do not depend
on how many run together.  Several operators (``operators`` a mapping agent -> arm): episode by
episode in ``consensus_env.parallel_env(operators=...)``, every agent acting through the same
policy; an episode's return, efforts and final distance are then means over its agents.  An
episode ends when it is terminated (the closed loop failed) or truncated (the time limit).
Without measurement noise, with a fixed target, a network whose links draw nothing (no jitter,
loss or random switching) and an operator that draws nothing, the episodes are deterministic:
every seed gives the same numbers (the standard deviations are 0).  :func:`deterministic_episodes`
is that rule (the result's ``deterministic``); ``once_if_deterministic=True`` then reports the
first seed only, the result's ``seeds_represented`` naming every seed it stands for (the
benchmark's cells do), after checking that the first two seeds agree (:data:`VERIFY_SEEDS`).
``target="random"``, a noisy scenario or network, or a noisy human model makes the seeds
matter.

Metrics, per episode, read from the env's ``info`` at the episode's last step:

==================  ===========  ===================================================================
key                 unit         meaning
==================  ===========  ===================================================================
return              -            sum of the rewards (with the failure price of a failed episode)
effort_l2           N^2 s        integral of ||F||^2 dt (``info["effort_l2"]``)
effort_l1           N s          integral of ||F|| dt (``info["effort_l1"]``)
final_distance      m            ||c - x_h||, consensus to target (``info["distance"]``)
shift               m            ||c - c(engagement)||, equilibrium shift (``info["shift_norm"]``)
gain                m/(N s^1/2)  shift / sqrt(effort_l2): an empirical manipulability; None if the
                                 operator spent no effort (the zero operator)
==================  ===========  ===================================================================

and ``failed`` (the closed loop failed: ``info["failed"]``, or a status other than "ok" from an
env that does not report it), ``failure_price`` (``info["failure_price"]``, None where the env
does not report it), ``status``, ``seed``, ``target``, ``time``, ``clipped`` and ``max_gap``;
with ``certificates=True`` also ``certificate_ratio`` (:func:`certificate_ratios`).

The result (JSON-serialisable, no NaN: undefined values are None) has, for each metric except
the gain, ``mean_<metric>``, ``std_<metric>`` (population standard deviation, ddof = 0) and
``ci95_<metric>`` (the 95 % Student-t confidence interval of the mean over the episodes,
``[low, high]``, None with one episode); the gain has ``gain`` (the mean of the defined
per-episode gains, None if there is none), ``std_gain``, ``ci95_gain`` and ``gain_episodes``.
It also has the settings (``operator``, ``label`` (the name it is shown and paired under: the
model file's stem for a trained operator with ``model``, ``"trained (<shipped file's stem>)"``
for ``"trained"``, else the operator's name; :func:`operator_label`), ``algo``, ``alpha``, ``controller``, ``KI``, ``plant``,
``episodes`` (run), ``seed`` (the first), ``seeds`` (run), ``deterministic``, ``seeds_represented``
(the seeds the episodes stand for: ``seeds`` unless a deterministic evaluation ran once), ``target``, ``operators`` and the env's effective
``duration`` etc.), ``returns`` (one per episode), ``failures`` (how many episodes failed),
``statuses`` (one per episode, "ok", "diverged", "singular" or "saturated"), ``all_ok``, ``units`` and
``per_episode``.

Paired comparison.  Two operators evaluated on the same seeds meet the same targets (and
noise), so their per-seed differences are far less noisy than the difference of two means:
:func:`paired_difference` gives, per metric, the mean difference ``result - reference``, its
95 % Student-t confidence interval and on how many seeds ``result`` is better (higher return,
lower effort, lower final distance).  ``consensus-env evaluate --against pd`` also evaluates PD
on the same seeds and settings and prints both summaries and the paired block (its ``--json``
and ``--out`` output adds ``against``, PD's result, and ``paired``).

The trained operators load the shipped model of the evaluated cell (alpha, controller, and for
the kinematic controller the PI servo's KI, the scenario's 10 when ``KI`` is None) through
:func:`baselines.policies.trained.trained_policy`: ``"cmaes"``, ``"ppo"`` and ``"sac"`` that
algorithm's, ``"trained"`` the first shipped of cmaes, ppo, sac (or ``algo``'s: ``--operator
trained --algo ppo`` is ``--operator ppo``); any of them loads the file ``model`` instead.  A
missing model raises FileNotFoundError naming the algorithm, the cell and the ``consensus-env
train`` command that ships it.

The statistics (:func:`summarise`, :func:`t_quantile`, :func:`confidence_interval`,
:func:`paired_difference`, ...) live in :mod:`baselines.experiments.statistics`, the rollouts
(:func:`run_episodes`, :func:`run_parallel_episodes`, :func:`certificate_ratios`) in
:mod:`baselines.experiments.rollouts`; both are re-exported here.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping
from pathlib import Path

from consensus_env import STATUSES, backends  # noqa: F401 - STATUSES: re-exported
from consensus_env.cell import DYNAMIC, KINEMATIC, scenario_KI, takes_KI
from consensus_env.envs import GYM_ID
from consensus_env.files import atomic_write_text
from consensus_env.options import add_fields
from consensus_env.scenarios import CONTROLLERS, configuration, configuration_label

from ..arguments import (
    PAPER_TARGET,
    check_int,
    check_number,  # noqa: F401 - re-exported
    check_target,
    jsonable,
)
from ..policies import registry
from .evaluate_config import EvaluateConfig, check_episodes, check_seed, config_from_args
from .operator_choice import (
    HUMAN_PREFIX,
    OPERATORS,
    RECORDING_PREFIX,
    check_operator_options,
    make_operator,
    operator_cell,
    operator_label,
    operator_name,
)
from .rollouts import certificate_ratios, deterministic_episodes, run_episodes, run_parallel_episodes
from .statistics import (
    BETTER,
    CONFIDENCE,  # noqa: F401 - re-exported
    METRICS,
    PAIRED_METRICS,
    UNITS,
    compact,
    confidence_interval,
    episode_gain,
    format_paired,
    paired_difference,
    summarise,
    t_quantile,
)

__all__ = [
    "evaluate",
    "run_episodes",
    "certificate_ratios",
    "run_parallel_episodes",
    "deterministic_episodes",
    "make_operator",
    "check_operator_options",
    "operator_cell",
    "operator_name",
    "operator_label",
    "RECORDING_PREFIX",
    "HUMAN_PREFIX",
    "summarise",
    "episode_gain",
    "t_quantile",
    "confidence_interval",
    "paired_difference",
    "format_paired",
    "compact",
    "EvaluateConfig",
    "config_from_args",
    "check_episodes",
    "check_seed",
    "format_summary",
    "add_arguments",
    "run",
    "OPERATORS",
    "METRICS",
    "BETTER",
    "PAIRED_METRICS",
    "MAX_NUM_ENVS",
    "DEFAULT_ALPHA",
    "PAPER_TARGET",
    "CONTROLLERS",
]

#: Worlds stepped together by one vector env.
MAX_NUM_ENVS = 8
#: The paper's integral gain of Sec. V-A (the env's default).
DEFAULT_ALPHA = 10.0


def _scenario_kwargs(alpha, controller, KI, scenario=None) -> dict:
    """The scenario options of an evaluation (None: keep the scenario's, the env's default
    scenario when ``scenario`` is None); the Scenario checks their values, this function only
    that KI comes with the kinematic controller (the only one with a PI servo)."""
    kwargs = {k: v for k, v in dict(alpha=alpha, controller=controller).items() if v is not None}
    if KI is not None:
        effective = controller if controller is not None else getattr(scenario, "controller", DYNAMIC)
        if not takes_KI(effective):
            raise ValueError(
                f"KI (the PI servo's integral gain) applies only to controller={KINEMATIC!r}, "
                f"got KI={KI!r} with controller={effective!r}"
            )
        kwargs["KI"] = KI
    return kwargs


def _check_seeds(episodes, seed, seeds) -> list[int]:
    if seeds is not None:
        if episodes is not None or seed is not None:
            raise ValueError("give seeds, or episodes and seed, not both")
        if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__iter__"):
            raise ValueError(f"seeds must be a sequence of integers >= 0, got {seeds!r}")
        try:
            out = [check_seed(s) for s in seeds]
        except ValueError as exc:
            raise ValueError(f"seeds: {exc}") from None
        if not out:
            raise ValueError("seeds must name at least one seed, got an empty sequence")
        return out
    if episodes is None or seed is None:
        raise ValueError("evaluate needs episodes and seed (or seeds)")
    episodes = check_episodes(episodes)
    seed = check_seed(seed)
    return list(range(seed, seed + episodes))


# --- the evaluation -----------------------------------------------------------------------------------
#: Seeds a deterministic run still runs (``once_if_deterministic``): the second checks the first
#: stands for it, so an operator that declares ``deterministic`` but draws from its seeds is caught.
#: The worlds run as one batch after one warm-up, so the second costs little.
VERIFY_SEEDS = 2


def _check_same_episodes(name: str, per_episode: list) -> None:
    """ValueError unless the episodes of ``per_episode`` (seeds that a deterministic run claims
    give the same episode) agree in every metric, up to rounding (the worlds of one batch)."""
    first = per_episode[0]
    for ep in per_episode[1:]:
        for key, value in first.items():
            if key in ("seed", "trajectory"):
                continue
            other = ep[key]
            same = (
                math.isclose(value, other, rel_tol=1e-9, abs_tol=1e-12)
                if isinstance(value, float) and isinstance(other, float)
                else value == other
            )
            if not same:
                raise ValueError(
                    f"operator {name!r} declares deterministic=True, but seeds {first['seed']} and {ep['seed']} "
                    f"gave different episodes ({key} {value!r} against {other!r}): its actions must be a "
                    "function of its observations alone, or it must not declare deterministic"
                )


def evaluate(
    operator,
    *,
    episodes: int | None = None,
    seed: int | None = None,
    seeds=None,
    alpha: float | None = None,
    controller: str | None = None,
    KI: float | None = None,
    target=PAPER_TARGET,
    operators: Mapping | None = None,
    num_envs: int | None = None,
    model: str | None = None,
    algo: str | None = None,
    trajectories: bool = False,
    progress: bool = False,
    record=None,
    video=None,
    certificates: bool = False,
    once_if_deterministic: bool = False,
    **env_kwargs,
) -> dict:
    """Run ``operator`` for one episode per seed; return the metrics (see the module doc).

    ``operator``: a registered name (``"zero"``, ``"pd"``, ``"proportional"``, the trained
    ``"trained"``, ``"cmaes"``, ``"ppo"``, ``"sac"``, the human models; see :func:`make_operator`:
    ``model`` is a trained operator's own model file, ``algo`` the algorithm whose shipped model
    ``"trained"`` loads) or a callable mapping batched
    observations ``(B, D)`` to actions ``(B, 2)``.  Seeds: ``episodes`` and ``seed`` (seeds
    ``seed, ..., seed + episodes - 1``) or ``seeds``.  ``alpha``, ``controller`` and ``KI`` (the PI
    servo's integral gain, kinematic mode only) set the controller; None keeps the scenario's
    (``scenario=`` in ``env_kwargs``, e.g. :func:`~consensus_env.scenarios.teleoperator_scenario`,
    else the paper's: alpha = 10, ``"dynamic"``, KI = 10);
    ``target`` is ``(x, y)`` (default: the paper's x_h), ``"paper"`` or ``"random"`` (with
    ``operators``, also a mapping agent -> target); ``operators`` (a mapping agent -> arm) runs
    the PettingZoo env with every agent acting through ``operator``; ``env_kwargs`` go to the env
    (e.g. ``duration=20.0``, ``plant="analytic"``; unknown names raise ValueError).
    ``num_envs``: worlds per vector env (default ``min(episodes, 8)``; it does not change the
    numbers; one operator only).  ``trajectories=True`` adds each episode's consensus ``{"t":
    [...], "consensus": [[x, y], ...]}`` (absolute time, from engagement) to ``per_episode``
    (one operator only).  ``progress`` shows a tqdm bar over agent steps.

    ``operator="recording:DIR"`` replays a recorded operator on its recorded settings and seeds
    (default: every recorded seed); other settings or seeds are refused (ValueError), since that
    would be an open-loop replay, not the recorded person.  ``record=DIR`` also records the
    episodes (Minari, :func:`consensus_env.recording.record_episodes`) and ``video=DIR`` writes
    one MP4 per episode (:func:`consensus_env.recording.record_video`, the ``rgb_array`` frames);
    one operator only, each re-running the deterministic episodes in a single env.
    ``certificates=True`` adds each episode's ``certificate_ratio`` (:func:`certificate_ratios`,
    one operator only, re-running the episodes too).  ``once_if_deterministic=True`` reports
    only the first seed when :func:`deterministic_episodes` proves every seed gives the same
    episode (the result then has ``episodes`` 1, ``seeds`` the first seed and
    ``seeds_represented`` all of them); it runs the first :data:`VERIFY_SEEDS` seeds and raises
    ValueError when they differ (an operator that declares ``deterministic`` falsely).

    Returns a JSON-serialisable dict (no NaN: undefined values are None); see the module doc.
    """
    import gymnasium

    import consensus_env  # noqa: F401 - registers the env

    recorded = isinstance(operator, str) and operator.startswith(RECORDING_PREFIX)
    if recorded and episodes is None and seed is None and seeds is None:
        from consensus_env.recording import load_recording

        seeds = load_recording(operator[len(RECORDING_PREFIX) :]).seeds
    seed_list = _check_seeds(episodes, seed, seeds)
    n = len(seed_list)
    if (record is not None or video is not None or certificates) and operators is not None:
        raise ValueError("record, video and certificates apply only to one operator (operators=None)")
    if not isinstance(certificates, bool):
        raise ValueError(f"certificates must be True or False, got {certificates!r}")
    if not isinstance(once_if_deterministic, bool):
        raise ValueError(f"once_if_deterministic must be True or False, got {once_if_deterministic!r}")
    if recorded and operators is not None:
        raise ValueError("a recorded operator replays a single-operator recording: operators must be None")
    if recorded and (record is not None or video is not None or certificates):
        raise ValueError(
            "a recorded operator is already recorded: record, video and certificates apply to live operators"
        )
    scen = _scenario_kwargs(alpha, controller, KI, env_kwargs.get("scenario"))
    tgt = check_target(target, allow_mapping=operators is not None)
    if operators is not None:
        if not isinstance(operators, Mapping) or not operators:
            raise ValueError(
                f"operators must be None or a non-empty mapping agent name -> arm index, got {operators!r}"
            )
        if num_envs is not None or trajectories:
            raise ValueError("num_envs and trajectories apply only to one operator (operators=None)")
        operators = dict(operators)
    if num_envs is None:
        num_envs = min(n, MAX_NUM_ENVS)
    num_envs = check_int("num_envs", num_envs, 1)
    for reserved in ("num_envs", "vectorization_mode", "render_mode", "seeds"):
        if reserved in env_kwargs:
            raise ValueError(f"{reserved} is not an env keyword argument of evaluate()")

    policy = None
    per_episode: list[dict] = []
    cfg = None
    bar = None
    represented = list(seed_list)  # the seeds the episodes run stand for
    deterministic = False

    def start_bar(total_steps):
        if progress:
            from tqdm.auto import tqdm

            return tqdm(total=total_steps, desc=f"evaluate {operator_name(operator)}", unit="step", file=sys.stderr)
        return None

    try:
        if operators is not None:
            env = consensus_env.parallel_env(operators=operators, target=tgt, **scen, **env_kwargs)
            try:
                cfg = env.config
                policy = make_operator(operator, env, model=model, algo=algo, **operator_cell(cfg))
                deterministic = deterministic_episodes(cfg, policy)
                if deterministic and once_if_deterministic:
                    seed_list, n = seed_list[:VERIFY_SEEDS], min(n, VERIFY_SEEDS)
                bar = start_bar(n * cfg.max_agent_steps)
                per_episode = run_parallel_episodes(env, policy, seed_list, bar)
            finally:
                env.close()
        else:
            start = 0
            while start < n:
                size = min(num_envs, n - start)
                env = gymnasium.make_vec(
                    GYM_ID, num_envs=size, vectorization_mode="vector_entry_point", target=tgt, **scen, **env_kwargs
                )
                try:
                    if policy is None:
                        cfg = env.config
                        policy = make_operator(operator, env, model=model, algo=algo, **operator_cell(cfg))
                        deterministic = deterministic_episodes(cfg, policy)
                        if deterministic and once_if_deterministic and n > VERIFY_SEEDS:
                            seed_list, n = seed_list[:VERIFY_SEEDS], VERIFY_SEEDS
                            if size > n:
                                continue  # this env closes; the next one has the verifying worlds
                    if bar is None:
                        bar = start_bar(n * cfg.max_agent_steps)
                    chunk = seed_list[start : start + size]
                    if recorded:  # the recorded operator acts only on its own settings and seeds
                        policy.check_env(env)
                    registry.reset_operator(policy, chunk)
                    per_episode += run_episodes(env, policy, chunk, trajectories, bar)
                finally:
                    env.close()
                start += size
    finally:
        if bar is not None:
            bar.close()
    if deterministic and once_if_deterministic and n > 1:
        _check_same_episodes(operator_name(operator), per_episode)
        seed_list, n, per_episode = seed_list[:1], 1, per_episode[:1]

    if record is not None or video is not None:
        _record_and_film(operator, policy, seed_list, record, video, target=tgt, **scen, **env_kwargs)
    if certificates:
        for ep, worst in zip(per_episode, certificate_ratios(policy, seed_list, target=tgt, **scen, **env_kwargs)):
            ep["certificate_ratio"] = worst
    sc = cfg.scenario
    statuses = [e["status"] for e in per_episode]
    settings = {
        "operator": operator_name(operator),
        "label": operator_label(operator, model, policy),
        "alpha": sc.alpha,
        "controller": sc.controller,
        "KI": jsonable(scenario_KI(sc)),
        "plant": getattr(sc, "plant", "pymunk"),
        "episodes": n,
        "seed": seed_list[0],
        "seeds": seed_list,
        "deterministic": deterministic,
        "seeds_represented": represented,
        "target": tgt if isinstance(tgt, str) else jsonable(tgt),
        "operators": operators,
        "duration": cfg.duration,
        "engage_time": cfg.engage_time,
        "action_period": cfg.action_period,
        "max_force": cfg.max_force,
        "w_track": cfg.w_track,
        "w_effort": cfg.w_effort,
        "model": model,
        "algo": algo,
        "env_kwargs": jsonable(env_kwargs),
    }
    return {
        **settings,
        **summarise(per_episode),
        "units": dict(UNITS),
        "statuses": statuses,
        "all_ok": all(s == "ok" for s in statuses),
        "per_episode": per_episode,
    }


def _record_and_film(operator, policy, seeds, record, video, **env_kwargs) -> None:
    """Re-run the (deterministic) episodes of ``policy`` in single envs to record and film them."""
    from consensus_env import recording

    name = operator_name(operator)
    if record is not None:
        recording.record_episodes(registry.episode_policy(policy, seeds), seeds, record, operator=name, **env_kwargs)
    if video is not None:
        out = Path(video)
        out.mkdir(parents=True, exist_ok=True)
        for s in seeds:
            single = registry.episode_policy(policy, [s])
            recording.record_video(single, out / f"{name.replace(':', '_')}_seed{s}.mp4", seed=s, **env_kwargs)


# --- output -------------------------------------------------------------------------------------------
def _f(v, fmt: str = ".4g") -> str:
    return "n/a" if v is None else format(v, fmt)


def _ci(v, fmt: str = ".4g") -> str:
    return "" if v is None else f"[{format(v[0], fmt)}, {format(v[1], fmt)}]"


def format_summary(result: dict) -> str:
    """A readable multi-line summary of an :func:`evaluate` result: mean +- std and the 95 %
    confidence interval of the mean of each metric."""
    r = result
    ki = "" if r["KI"] is None else f", KI = {r['KI']}"
    plant = "" if r.get("plant", "pymunk") == "pymunk" else f", {r['plant']} plant"
    tgt = (
        r["target"]
        if r["target"] == "random"
        else (f"({r['target'][0]:g}, {r['target'][1]:g}) m" if isinstance(r["target"], list) else str(r["target"]))
    )
    seeds = r["seeds"]
    span = (
        f"seeds {seeds[0]}..{seeds[-1]}" if seeds == list(range(seeds[0], seeds[0] + len(seeds))) else f"seeds {seeds}"
    )
    lines = [
        f"operator {r.get('label', r['operator'])} on the {r['controller']} controller, alpha = {r['alpha']:g}{ki}{plant}",
        f"{r['episodes']} episode(s), {span}, target {tgt}, {r['duration']:g} s after a {r['engage_time']:g} s warm-up",
    ]
    rows = [
        ("return", "return", ""),
        ("effort_l2", "effort  int |F|^2 dt", "N^2 s"),
        ("effort_l1", "effort  int |F| dt", "N s"),
        ("final_distance", "final distance to target", "m"),
        ("shift", "equilibrium shift", "m"),
    ]
    for key, label, unit in rows:
        lines.append(
            f"  {label:<26} {_f(r['mean_' + key]):>10} +- {_f(r['std_' + key]):<10} {unit:<6} "
            f"{_ci(r['ci95_' + key])}".rstrip()
        )
    lines.append(
        f"  {'gain  shift/sqrt(effort)':<26} {_f(r['gain']):>10} +- {_f(r['std_gain']):<10} m/(N s^1/2) "
        f"{_ci(r['ci95_gain'])}".rstrip()
        + ("" if r["gain_episodes"] == r["episodes"] else f"  ({r['gain_episodes']} episode(s) with effort)")
    )
    if r["episodes"] > 1:
        lines.append("  (brackets: 95% t confidence interval of the mean over the episodes)")
    ratios = [e.get("certificate_ratio") for e in r["per_episode"]]
    if any("certificate_ratio" in e for e in r["per_episode"]):
        worst = [v for v in ratios if v is not None]
        lines.append(
            "  gain certificates, worst measured/bound: "
            + ("n/a (no episode meets the assumptions)" if not worst else ", ".join(f"{v:.3g}" for v in ratios))
        )
    counts = {s: r["statuses"].count(s) for s in dict.fromkeys(r["statuses"])}
    lines.append(
        "  status: "
        + ", ".join(f"{s} x{n}" for s, n in counts.items())
        + f"; failures: {r['failures']} of {r['episodes']}"
    )
    return "\n".join(lines)


# --- command line -------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``consensus-env evaluate``: the fields of :class:`EvaluateConfig`."""
    add_fields(parser, EvaluateConfig)


def run(args: argparse.Namespace) -> int:
    """Evaluate; print the JSON object (``--json``) or a summary.  Exit 1 if an episode did not
    end "ok", 2 on a usage problem (one line on stderr)."""
    prog = "consensus-env evaluate"
    cfg = config_from_args(args)
    env_kwargs = {} if cfg.duration is None else {"duration": cfg.duration}
    if cfg.plant is not None:
        env_kwargs["plant"] = cfg.plant
    if cfg.weights is not None:
        env_kwargs["weights"] = cfg.weights
    try:
        out = None if cfg.out is None else backends.check_output_file(cfg.out, "--out")
        seeding = dict(episodes=10 if cfg.episodes is None else cfg.episodes, seed=cfg.seed or 0)
        if cfg.operator.startswith(RECORDING_PREFIX) and cfg.episodes is None and cfg.seed is None:
            seeding = {}  # the recorded seeds
        fields = {**configuration(cfg.config), **(cfg.set or {})}  # Scenario fields of every episode
        if "plant" in fields and "plant" in env_kwargs:
            raise ValueError("plant is given by --config/--set and by --plant: give it once")
        settings = dict(alpha=cfg.alpha, controller=cfg.controller, KI=cfg.KI, target=cfg.target, **env_kwargs)
        against_fields = None if cfg.against_config is None else configuration(cfg.against_config)
        check_operator_options(cfg.operator, cfg.model, cfg.algo)
        result = evaluate(
            cfg.operator,
            model=cfg.model,
            algo=cfg.algo,
            progress=not cfg.no_progress,
            record=cfg.record,
            video=cfg.video,
            certificates=cfg.certificates,
            **seeding,
            **settings,
            **fields,
        )
        reference = paired = None
        if cfg.against is not None or against_fields is not None:
            # the same seeds (a recording's own included) and settings, the shipped model if trained;
            # with --against-config the same operator (or --against's) under that configuration
            if cfg.against is None:
                own = dict(model=cfg.model, algo=cfg.algo)
            else:
                own = {}
            reference = evaluate(
                cfg.operator if cfg.against is None else cfg.against,
                seeds=result["seeds"],
                progress=not cfg.no_progress,
                **own,
                **settings,
                **(fields if against_fields is None else against_fields),
            )
            if against_fields is not None:  # the two configurations name the two sides
                result["label"] += f" [{configuration_label(fields)}]"
                reference["label"] += f" [{configuration_label(against_fields)}]"
            paired = paired_difference(result, reference)
        output = result if paired is None else {**result, "against": reference, "paired": paired}
        if out is not None:
            atomic_write_text(
                backends.prepare_output_file(out, "--out"), json.dumps(output, indent=1, allow_nan=False) + "\n"
            )
    except ImportError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:  # a missing trained operator names its cell (make_operator)
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    if cfg.json:
        print(json.dumps(output, allow_nan=False))
    else:
        print(format_summary(result))
        if paired is not None:
            print()
            print(format_summary(reference))
            print()
            names = f"{paired['operator_label']} - {paired['reference_label']}"
            print(f"paired difference over the same seeds ({names}, per seed):")
            print("\n".join("  " + line for line in format_paired(paired).splitlines()))
    if reference is not None and not reference["all_ok"]:
        return 1
    return 0 if result["all_ok"] else 1
