"""The sweep behind ``consensus-env train``'s PPO and SAC defaults: an ablation of one factor
at a time, several training seeds per setting, each final policy scored against PD on held-out
episodes that no run trained or chose on.

Every setting is a set of :class:`~baselines.training.config.TrainConfig` overrides of
``--from`` (a reference point: :data:`REFERENCES`), so a row keeps its meaning when the
defaults change.  A run is ``train_config`` into ``OUT/runs/<setting>__<algo>__alpha<A>__seed<S>``,
then :func:`~baselines.experiments.evaluate.evaluate` of its model and of PD on the score seeds
(``--score-seed``, ``--score-episodes``, ``--score-plant``), written to ``score.json`` beside it;
finished runs are reused (resumable).  ``table`` prints the markdown table of a directory::

    python -m baselines.training.ablation run --out /tmp/ablation --settings working,gae1 --seeds 1,2
    python -m baselines.training.ablation table --out /tmp/ablation

The score seeds default to 40000.. (distinct from the learning-curve seeds 10000.. and from the
acceptance seeds 20000..).  Training runs single-threaded; the runs are tasks of the shared
runner (:func:`consensus_env.backends.run_tasks`): ``--workers`` of them side by side in local
processes (``--jobs`` is the same option), or Ray tasks with ``--backend ray`` (``--address``).
Each run writes its own records into ``OUT/runs`` (the one cache: a finished run is reused, an
interrupted sweep resumes), so with Ray every node must see ``OUT``.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from consensus_env import backends
from consensus_env.options import ADDRESS, BACKEND, OUT, WORKERS, arg_int

from ..arguments import TIMESTEPS
from .config import TrainConfig

__all__ = ["REFERENCES", "SETTINGS", "run_one", "run_sweep", "table_rows", "format_table", "main"]

#: Reference points the settings override.  ``working``: the setting that first learnt (the
#: analytic plant at 1 substep, 16 copies of 256 steps, batches of 1024, gamma 0.99, GAE 0.95,
#: observation and reward normalisation, constant learning rate); ``legacy``: TrainConfig's
#: defaults before this sweep, on the same plant; ``defaults``: today's TrainConfig.
REFERENCES = {
    "working": dict(
        n_envs=16,
        n_steps=256,
        batch_size=1024,
        gamma=0.99,
        gae_lambda=0.95,
        normalize_obs=True,
        normalize_reward=True,
        lr_schedule="constant",
        learning_rate=3e-4,
        log_std_init=-2.5,
        env_kwargs={"plant": "analytic", "substeps": 1},
    ),
    "legacy": dict(
        n_envs=8,
        n_steps=512,
        batch_size=256,
        gamma=0.995,
        gae_lambda=1.0,
        normalize_obs=False,
        normalize_reward=True,
        lr_schedule="linear",
        learning_rate=3e-4,
        log_std_init=-2.5,
        env_kwargs={"plant": "analytic", "substeps": 1},
    ),
    "defaults": {},
}
#: One factor at a time: name -> (reference, overrides).
SETTINGS = {
    "working": ("working", {}),
    "legacy": ("legacy", {}),
    "gae1": ("working", {"gae_lambda": 1.0}),
    "gamma0.995": ("working", {"gamma": 0.995}),
    "gamma0.999": ("working", {"gamma": 0.999}),
    "no_obs_norm": ("working", {"normalize_obs": False}),
    "no_reward_norm": ("working", {"normalize_reward": False}),
    "envs8_batch256": ("working", {"n_envs": 8, "n_steps": 512, "batch_size": 256}),
    "envs32": ("working", {"n_envs": 32, "n_steps": 128}),
    "std-3.5": ("working", {"log_std_init": -3.5}),
    "std-1.5": ("working", {"log_std_init": -1.5}),
    "std-0.5": ("working", {"log_std_init": -0.5}),
    "lr_linear": ("working", {"lr_schedule": "linear"}),
    "lr1e-3": ("working", {"learning_rate": 1e-3}),
    "defaults": ("defaults", {}),
    "sac_ent0.01": ("working", {"ent_coef": "auto_0.01"}),
}


def config_of(setting: str, algo: str, alpha: float, seed: int, timesteps: int, **extra) -> TrainConfig:
    """The :class:`TrainConfig` of one run of ``setting`` (``extra``: further overrides)."""
    if setting not in SETTINGS:
        raise ValueError(f"unknown setting {setting!r}; choose from {list(SETTINGS)}")
    ref, over = SETTINGS[setting]
    fields = {**REFERENCES[ref], **over, **extra}
    return replace(TrainConfig(algo=algo, alpha=alpha, seed=seed, timesteps=timesteps), **fields)


def run_name(setting: str, algo: str, alpha: float, seed: int) -> str:
    return f"{setting}__{algo}__alpha{alpha:g}__seed{seed}"


def _score_name(score_env: dict, seeds) -> str:
    return f"score__{score_env.get('plant', 'pymunk')}__{seeds[0]}+{len(seeds)}.json"


def _pd_result(out: Path, env: dict, seeds: list) -> dict:
    """PD's evaluation on ``env`` and ``seeds``, computed once per directory."""
    from ..experiments.evaluate import evaluate

    key = json.dumps({**env, "seeds": [seeds[0], len(seeds)]}, sort_keys=True)
    path = out / "pd" / (hashlib.sha256(key.encode()).hexdigest()[:16] + ".json")
    if path.is_file():
        return json.loads(path.read_text())
    pd = evaluate("pd", seeds=seeds, **env)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(pd))
    return pd


def score_run(run_dir, score_seeds, score_env, out=None) -> dict:
    """Score a finished run (its ``settings.json`` and model) against PD on ``score_seeds`` and
    ``score_env`` (env options: plant, substeps); writes and returns the record (reused if
    present).  ``out``: where PD's evaluations are kept (default: two levels up)."""
    from ..experiments.evaluate import evaluate, paired_difference

    run_dir = Path(run_dir)
    seeds = list(score_seeds)
    score_file = run_dir / _score_name(score_env, seeds)
    if score_file.is_file():
        return json.loads(score_file.read_text())
    result = json.loads((run_dir / "settings.json").read_text())
    cfg = result["config"]
    setting, algo, alpha, seed = run_dir.name.split("__")  # run_name()
    task = result.get("ablation") or dict(setting=setting, algo=algo, alpha=float(alpha[5:]), seed=int(seed[4:]))
    env = {"alpha": cfg["alpha"], "controller": cfg["controller"], "target": "random", **score_env}
    if cfg["KI"] is not None:
        env["KI"] = cfg["KI"]
    trained = evaluate("trained", model=result["files"]["model"], seeds=seeds, **env)
    pd = _pd_result(Path(out) if out is not None else run_dir.parent.parent, env, seeds)
    paired = paired_difference(trained, pd)["metrics"]["return"]
    with open(run_dir / "learning_curve.csv", newline="") as fh:
        curve = [(int(r["timesteps"]), float(r["mean_return"])) for r in csv.DictReader(fh)]
    pd_curve = result["pd_reference"]["mean_return"]
    passed = [t for t, r in curve if r > pd_curve]
    record = {
        **task,
        "score_env": dict(score_env),
        "score_seeds": [seeds[0], seeds[-1]],
        "return": trained["mean_return"],
        "pd_return": pd["mean_return"],
        "effort_l2": trained["mean_effort_l2"],
        "pd_effort_l2": pd["mean_effort_l2"],
        "diff": paired["mean"],
        "diff_ci95": paired["ci95"],
        "better": paired["better"],
        "n": paired["n"],
        "failures": trained["failures"],
        "train_seconds": result["train_seconds"],
        "timesteps_done": result["timesteps_done"],
        "first_above_pd": passed[0] if passed else None,
        "curve_final": curve[-1][1],
        "curve_pd": pd_curve,
    }
    score_file.write_text(json.dumps(record, indent=2) + "\n")
    return record


def run_one(task: dict) -> dict:
    """Train one run unless finished (``task``: setting, algo, alpha, seed, timesteps, out,
    score_seeds, score_env), then :func:`score_run` it."""
    import torch

    from .run import train_config

    torch.set_num_threads(1)
    out = Path(task["out"]) / "runs" / run_name(task["setting"], task["algo"], task["alpha"], task["seed"])
    if not (out / "settings.json").is_file():
        cfg = config_of(task["setting"], task["algo"], task["alpha"], task["seed"], task["timesteps"])
        result = train_config(cfg, out, progress=False)
        record = {k: task[k] for k in ("setting", "algo", "alpha", "seed")}
        path = Path(result["files"]["settings"])
        path.write_text(json.dumps({**json.loads(path.read_text()), "ablation": record}, indent=2) + "\n")
    return score_run(out, task["score_seeds"], task["score_env"], task["out"])


def _own_session() -> None:
    """A worker in a session of its own: where the kernel groups processes by session
    (autogroup scheduling), each run then gets a session's share of the cores, not a part of
    one shared by every run of the sweep."""
    import os

    try:
        os.setsid()
    except OSError:  # already a session or group leader
        pass


def _sweep_task(task: dict) -> dict:
    """:func:`run_one` as a task of the sweep: in a worker process of the local pool, first in
    a session of its own (:func:`_own_session`; never the calling process, which keeps its
    terminal)."""
    import multiprocessing

    if multiprocessing.parent_process() is not None:
        _own_session()
    return run_one(task)


def run_sweep(
    out,
    settings,
    seeds,
    alphas,
    algo="ppo",
    timesteps=500_000,
    jobs=None,
    score_seed=40_000,
    score_episodes=32,
    score_env=None,
    *,
    backend="local",
    address=None,
) -> list[dict]:
    """Every (setting, alpha, seed) run, each one task of :func:`consensus_env.backends.run_tasks`
    on ``backend`` (``local``: ``jobs`` worker processes, default one per core up to the cap,
    ``jobs=1`` in this process; ``ray``: Ray tasks at ``address``); prints each record in the
    order of the runs as soon as it and those before it are done, and returns the records in
    that order.  A run already finished in ``out`` is reused (its records are its files)."""
    try:
        backends.check_workers(jobs)
    except ValueError as exc:
        raise ValueError(f"jobs (the local worker processes): {exc}") from None
    backends.check_options(backend, jobs, address)
    score_env = {"plant": "analytic", "substeps": 1} if score_env is None else dict(score_env)
    tasks = [
        dict(
            setting=s,
            algo=algo,
            alpha=float(a),
            seed=int(k),
            timesteps=int(timesteps),
            out=str(out),
            score_seeds=list(range(score_seed, score_seed + score_episodes)),
            score_env=score_env,
        )
        for a in alphas
        for s in settings
        for k in seeds
    ]
    for t in tasks:  # bad settings fail before anything runs
        config_of(t["setting"], t["algo"], t["alpha"], t["seed"], t["timesteps"])
    index = {id(t): i for i, t in enumerate(tasks)}
    records: list = [None] * len(tasks)
    shown = 0

    def done(task, record) -> None:
        nonlocal shown
        records[index[id(task)]] = record
        while shown < len(records) and records[shown] is not None:
            print(format_record(records[shown]), flush=True)
            shown += 1

    backends.run_tasks(_sweep_task, tasks, done, backend=backend, workers=jobs, address=address)
    return records


def format_record(r: dict) -> str:
    lo, hi = r["diff_ci95"]
    return (
        f"{r['setting']} {r['algo']} alpha={r['alpha']:g} seed={r['seed']}: {r['return']:.3f} vs PD "
        f"{r['pd_return']:.3f}, diff {r['diff']:+.3f} [{lo:.3f}, {hi:.3f}] better {r['better']}/{r['n']}, "
        f"{r['train_seconds']:.0f} s, first above PD at {r['first_above_pd']}"
    )


def _t_ci(values) -> tuple[float, list | None]:
    from ..experiments.evaluate import confidence_interval

    return float(np.mean(values)), confidence_interval(values)


def table_rows(out) -> list[dict]:
    """One row per (setting, algo, alpha, score env) of the score records under ``out``."""
    groups: dict = {}
    for f in sorted(Path(out).glob("runs/*/score*.json")):
        r = json.loads(f.read_text())
        key = (r["setting"], r["algo"], r["alpha"], json.dumps(r["score_env"], sort_keys=True), tuple(r["score_seeds"]))
        groups.setdefault(key, []).append(r)
    rows = []
    for (setting, algo, alpha, env, seeds), rs in groups.items():
        rs.sort(key=lambda r: r["seed"])
        ret, ret_ci = _t_ci([r["return"] for r in rs])
        diff, diff_ci = _t_ci([r["diff"] for r in rs])
        rows.append(
            dict(
                setting=setting,
                algo=algo,
                alpha=alpha,
                score_env=json.loads(env),
                score_seeds=list(seeds),
                seeds=[r["seed"] for r in rs],
                ret=ret,
                ret_ci=ret_ci,
                pd=float(np.mean([r["pd_return"] for r in rs])),
                diff=diff,
                diff_ci=diff_ci,
                per_seed=[(r["diff"], r["diff_ci95"], r["better"], r["n"]) for r in rs],
                effort=float(np.mean([r["effort_l2"] for r in rs])),
                pd_effort=float(np.mean([r["pd_effort_l2"] for r in rs])),
                seconds=float(np.mean([r["train_seconds"] for r in rs])),
                steps=rs[0]["timesteps_done"],
                first=[r["first_above_pd"] for r in rs],
                failures=sum(r["failures"] for r in rs),
            )
        )
    return rows


def _ci_text(ci) -> str:
    return "n/a" if ci is None or any(not math.isfinite(v) for v in ci) else f"[{ci[0]:.3f}, {ci[1]:.3f}]"


def format_table(rows) -> str:
    """The markdown ablation table of :func:`table_rows`."""
    head = (
        "| setting | algo | alpha | seeds | scored on | held-out return (95 % CI over seeds) | PD | trained - PD "
        "(95 % CI over seeds) | per seed: trained - PD [95 % CI over episodes], better | effort (PD) | "
        "first eval above PD (steps) | train s / run | agent steps |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        per = "; ".join(f"{d:+.3f} {_ci_text(ci)} {b}/{n}" for d, ci, b, n in r["per_seed"])
        first = ", ".join("never" if f is None else f"{f / 1000:.0f}k" for f in r["first"])
        lines.append(
            f"| {r['setting']} | {r['algo']} | {r['alpha']:g} | {','.join(map(str, r['seeds']))} | "
            f"{r['score_env'].get('plant', 'pymunk')}, {r['score_seeds'][0]}–{r['score_seeds'][-1]} | {r['ret']:.3f} "
            f"{_ci_text(r['ret_ci'])} | {r['pd']:.3f} | {r['diff']:+.3f} {_ci_text(r['diff_ci'])} | {per} | "
            f"{r['effort']:.0f} ({r['pd_effort']:.0f}) | {first} | {r['seconds']:.0f} | {r['steps']} |"
        )
    return "\n".join(lines)


def _list(kind):
    return lambda text: [kind(v) for v in text.split(",")]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m baselines.training.ablation", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="train and score every (setting, alpha, seed)")
    OUT.add(r, required=True)
    r.add_argument("--settings", type=_list(str), default=["working"], help=f"from {list(SETTINGS)}")
    r.add_argument("--seeds", type=_list(int), default=[1, 2])
    r.add_argument("--alphas", type=_list(float), default=[0.05])
    r.add_argument("--algo", default="ppo", choices=("ppo", "sac"))
    TIMESTEPS.add(r, default=500_000)
    BACKEND.add(r)
    WORKERS.add(r)
    r.add_argument(
        "--jobs",
        dest="workers",
        type=arg_int("--jobs", backends.check_workers),
        metavar="N",
        help="the same as --workers",
    )
    ADDRESS.add(r)
    c = sub.add_parser("score", help="score finished runs again on other seeds or another plant")
    OUT.add(c, required=True)
    c.add_argument("--runs", default="*", help="glob of run names under OUT/runs")
    for q in (r, c):
        q.add_argument("--score-seed", type=int, default=40_000)
        q.add_argument("--score-episodes", type=int, default=32)
        q.add_argument("--score-plant", default="analytic", help="analytic (at 1 substep) or pymunk (its default)")
    t = sub.add_parser("table", help="print the markdown table of a directory's runs")
    OUT.add(t, required=True)
    args = p.parse_args(argv)
    if args.cmd == "table":
        print(format_table(table_rows(args.out)))
        return 0
    env = {"plant": "analytic", "substeps": 1} if args.score_plant == "analytic" else {"plant": args.score_plant}
    if args.cmd == "score":
        seeds = range(args.score_seed, args.score_seed + args.score_episodes)
        for run_dir in sorted(Path(args.out).glob(f"runs/{args.runs}")):
            if (run_dir / "settings.json").is_file():
                print(format_record(score_run(run_dir, seeds, env, args.out)), flush=True)
        return 0
    run_sweep(
        args.out,
        args.settings,
        args.seeds,
        args.alphas,
        args.algo,
        args.timesteps,
        args.workers,
        args.score_seed,
        args.score_episodes,
        env,
        backend=args.backend,
        address=args.address,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
