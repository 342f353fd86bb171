"""Does breaking the network pay?  Failures of PD and hostile operators, per controller setting.

    consensus-env failures [--episodes N] [--seed S] [--configs paper,robust] [--out DIR]
        [--workers N] [--backend local|ray] [--plant pymunk|analytic] [--quick]

For every configuration (``paper``: the paper's controller; ``robust``: with
:data:`consensus_env.ROBUST`), every setting of the benchmark's sweep (dynamic alpha in
:data:`~baselines.experiments.benchmark.ALPHAS`, kinematic KI in
:data:`~baselines.experiments.benchmark.KIS` at alpha = 0) and every operator of
:data:`OPERATORS` (the zero operator, the paper's PD human and the registered hostile operators:
the policies of :mod:`baselines.policies.hostile` and any registered later), it runs ``episodes`` episodes on random targets with the
paper's Sec. V-D measurement noise (seeds ``seed, seed + 1, ...``; without noise a constant
policy would give the same trajectory on every seed), and counts the episodes whose closed
loop failed.  On each seed it also checks what the env promises: a failed episode's return is
below the zero operator's return on that seed (``pays``: the number of failed episodes that
return at least as much; it must be 0).

Output in ``OUT`` (atomic files; a rerun reuses every finished task file of the same
settings): ``OUT/tasks/*.json``, ``OUT/failures.json`` and ``OUT/failures.md`` (one table per
configuration: failures out of ``episodes`` per operator and setting, and the ``pays`` count).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from consensus_env import backends
from consensus_env.cell import DYNAMIC, Cell, sweep_cells
from consensus_env.files import atomic_write_text
from consensus_env.options import ALPHA, BACKEND, CONTROLLER, KI, NO_PROGRESS, OUT, PLANT, QUICK, SEED, WORKERS
from consensus_env.recording import encode
from consensus_env.scenarios import CONFIGURATIONS, PAPER_NOISE, PLANTS

from ..arguments import DURATION, EPISODES
from ..policies import registry

__all__ = [
    "failures",
    "run_task",
    "format_markdown",
    "trace",
    "format_trace",
    "CONFIGS",
    "DEFAULT_CONFIGS",
    "OPERATORS",
    "TRACED",
    "NOISE",
    "add_arguments",
    "run",
]

#: The configurations a study may compare (``consensus_env.scenarios.CONFIGURATIONS``).
CONFIGS = CONFIGURATIONS
#: The configurations compared by default: the paper's controller, and the robust options.
DEFAULT_CONFIGS = ("paper", "robust")
#: The paper's measurement noise of Sec. V-D.
NOISE = PAPER_NOISE
#: Operators, in table order: zero, PD and the registered hostile operators (those of
#: :mod:`baselines.policies.hostile`, and any registered with kind ``"hostile"``).  A live view:
#: one registered later is in the study.
OPERATORS = registry.registered_operators("hostile", include=("zero", "pd"))
#: The operators :func:`trace` (``--trace``) runs: those of the study and the proportional one.
TRACED = registry.registered_operators("hostile", include=("zero", "pd", "proportional"))
FORMAT = 1


def _settings(
    config: str, controller: str, alpha: float, KI, operator: str, episodes: int, seed: int, plant: str, duration
) -> dict:
    return {
        "format": FORMAT,
        "config_fields": encode(CONFIGS[config]),
        "config": config,
        "controller": controller,
        "alpha": float(alpha),
        "KI": None if KI is None else float(KI),
        "operator": operator,
        "episodes": int(episodes),
        "seed": int(seed),
        "plant": plant,
        "duration": duration,
    }


def run_task(s: dict) -> dict:
    """Run one (configuration, setting, operator) task; a pure function of its settings."""
    from .evaluate import evaluate

    env_kwargs = dict(CONFIGS[s["config"]], plant=s["plant"], noise=NOISE)
    if s["duration"] is not None:
        env_kwargs["duration"] = s["duration"]
    cell = dict(alpha=s["alpha"], controller=s["controller"], KI=s["KI"])
    op = s["operator"]
    if op not in ("zero", "pd"):  # a hostile operator: the registry's, seeded with the task's seed
        op = _operator(op, s["seed"], env_kwargs, cell)
    start = time.perf_counter()
    r = evaluate(
        op,
        seeds=list(range(s["seed"], s["seed"] + s["episodes"])),
        target="random",
        num_envs=min(16, s["episodes"]),
        **cell,
        **env_kwargs,
    )
    eps = r["per_episode"]
    return {
        "settings": s,
        "statuses": [e["status"] for e in eps],
        "returns": [e["return"] for e in eps],
        "times": [e["time"] for e in eps],
        "wall_time": time.perf_counter() - start,
    }


def _operator(name: str, seed: int, env_kwargs: dict, cell: dict):
    """The registered operator ``name`` made for an env of the task's settings."""
    import gymnasium

    from consensus_env.envs import GYM_ID

    env = gymnasium.make(GYM_ID, **Cell(**cell).options(), target="random", **env_kwargs)
    try:
        return registry.make_operator(name, env, seed=seed)
    finally:
        env.close()


def _tasks(configs, episodes, seed, plant, duration, alphas, KIs):
    cells = sweep_cells(alphas, KIs)
    return [
        _settings(c, *cell, op, episodes, seed, plant, duration) for c in configs for cell in cells for op in OPERATORS
    ]


def _name(s: dict) -> str:
    return f"{s['config']}_{Cell(s['controller'], s['alpha'], s['KI']).stem}_{s['operator']}"


def _summary(results: list[dict]) -> list[dict]:
    """One row per (configuration, setting): failures per operator and the ``pays`` count."""
    rows: dict = {}
    zero = {}
    for r in results:
        s = r["settings"]
        key = (s["config"], s["controller"], s["alpha"], s["KI"])
        if s["operator"] == "zero":
            zero[key] = r["returns"]
    for r in results:
        s = r["settings"]
        key = (s["config"], s["controller"], s["alpha"], s["KI"])
        row = rows.setdefault(
            key,
            {
                "config": s["config"],
                "controller": s["controller"],
                "alpha": s["alpha"],
                "KI": s["KI"],
                "episodes": s["episodes"],
                "failures": {},
                "pays": 0,
            },
        )
        failed = [st != "ok" for st in r["statuses"]]
        row["failures"][s["operator"]] = int(sum(failed))
        if key in zero and s["operator"] != "zero":
            row["pays"] += int(sum(f and ret >= z for f, ret, z in zip(failed, r["returns"], zero[key])))
    return list(rows.values())


def format_markdown(rows: list[dict]) -> str:
    """One table per configuration: failed episodes per operator and setting."""
    out = []
    for config in dict.fromkeys(r["config"] for r in rows):
        rs = [r for r in rows if r["config"] == config]
        ops = list(rs[0]["failures"])
        eps = rs[0]["episodes"]
        out.append(
            f"**{config}** ({'the paper' + chr(39) + 's controller' if not CONFIGS[config] else ', '.join(f'{k}={v}' for k, v in CONFIGS[config].items())}); failed episodes out of {eps} per cell:"
        )
        out.append("")
        out.append("| controller | alpha | KI | " + " | ".join(ops) + " | all | pays |")
        out.append("|---|---|---|" + "---:|" * (len(ops) + 2))
        for r in rs:
            fails = [r["failures"].get(o, 0) for o in ops]
            ki = "-" if r["KI"] is None else f"{r['KI']:g}"
            total = sum(f for o, f in zip(ops, fails) if o != "zero")
            n_ops = len([o for o in ops if o != "zero"])
            out.append(
                f"| {r['controller']} | {r['alpha']:g} | {ki} | "
                + " | ".join(str(f) for f in fails)
                + f" | {total}/{n_ops * eps} | {r['pays']} |"
            )
        out.append("")
    out.append(
        "'all': failed episodes of the PD and hostile operators together; 'pays': failed episodes whose "
        "return is at least the zero operator's on the same seed (the failure price makes it 0). Random "
        f"targets, measurement noise {NOISE}."
    )
    return "\n".join(out) + "\n"


def failures(
    out_dir="failures_out",
    *,
    episodes: int = 15,
    seed: int = 20_000,
    configs=DEFAULT_CONFIGS,
    plant: str = "pymunk",
    duration=None,
    alphas=None,
    KIs=None,
    backend: str = "local",
    workers: int | None = None,
    progress: bool = True,
) -> dict:
    """Run the sweep (see the module docstring) into ``out_dir``; return the payload."""
    from .benchmark import ALPHAS, KIS

    bad = [c for c in configs if c not in CONFIGS]
    if bad or not configs:
        raise ValueError(f"configs must name configurations from {list(CONFIGS)}, got {list(configs)!r}")
    if plant not in PLANTS:
        raise ValueError(f"plant must be one of {PLANTS}, got {plant!r}")
    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    tasks = _tasks(
        configs, episodes, seed, plant, duration, ALPHAS if alphas is None else alphas, KIS if KIs is None else KIs
    )
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"out_dir {out} exists and is not a directory")
    start = time.perf_counter()
    # tasks/<name>.json holds the task's result (its settings inside), reused when they are these
    done, _ = backends.run_cached(
        run_task,
        {_name(s): s for s in tasks},
        out / "tasks",
        pack=lambda s, data: data,
        unpack=lambda s, data: data if data["settings"] == s else None,
        progress=progress,
        desc="failures",
        backend=backend,
        workers=workers,
    )
    results = list(done.values())
    rows = _summary(results)
    payload = {
        "settings": {
            "episodes": episodes,
            "seed": seed,
            "configs": {c: {k: list(v) if isinstance(v, tuple) else v for k, v in CONFIGS[c].items()} for c in configs},
            "plant": plant,
            "noise": list(NOISE),
            "duration": duration,
            "operators": list(OPERATORS),
        },
        "rows": rows,
        "wall_time": time.perf_counter() - start,
    }
    atomic_write_text(out / "failures.json", json.dumps(payload, indent=1) + "\n")
    atomic_write_text(out / "failures.md", format_markdown(rows))
    return payload


def trace(
    operator: str,
    *,
    alpha: float,
    seed: int,
    controller: str = DYNAMIC,
    KI=None,
    config: str = "paper",
    noise=NOISE,
    every: int = 10,
    **env_kwargs,
) -> list[dict]:
    """One episode of ``operator`` ("pd", "zero" or a hostile policy's name) on a random target,
    recording what can leave its physical range first, every ``every`` agent steps and at the
    end: the elbow angles' distance to the singular configurations 0 and pi, the smallest
    ``|det J_hat|``, the smallest kinematic estimate ``theta_hat`` and the largest dynamic
    estimate ``|vartheta_hat|`` over the arms, the largest pivot gap and torque, the status."""
    import gymnasium

    from consensus_env.envs import GYM_ID

    if config not in CONFIGS:
        raise ValueError(f"config must be one of {list(CONFIGS)}, got {config!r}")
    if operator not in TRACED:
        raise ValueError(f"operator must be one of {TRACED}, got {operator!r}")
    kw = dict(CONFIGS[config], **Cell(controller, alpha, KI).options(), target="random", noise=noise, **env_kwargs)
    env = gymnasium.make(GYM_ID, **kw).unwrapped
    try:
        steps = env.config.max_agent_steps
        policy = registry.make_operator(operator, env, seed=seed)
        obs, info = env.reset(seed=seed)
        loop = env.task.loop
        ctl = loop.controller
        rows = []
        for k in range(steps):
            obs, _, term, trunc, info = env.step(policy(obs))
            if k % every == 0 or term or trunc:
                q2 = loop.q[:, 1]
                rows.append(
                    {
                        "step": k + 1,
                        "time": info["time"],
                        "status": info["status"],
                        "elbow_margin": float(np.min(np.minimum(np.abs(q2), np.abs(np.pi - np.abs(q2))))),
                        "det_min": float(np.min(np.abs(ctl.det))),
                        "theta_hat_min": float(ctl.theta_hat.min()),
                        "vartheta_hat_max": float(np.abs(ctl.vartheta_hat).max()),
                        "gap": float(np.max(loop.world.gap)),
                        "torque_max": float(np.abs(loop.tau).max()),
                        "return": info["return"],
                        "target": info["target"].tolist(),
                    }
                )
            if term or trunc:
                break
    finally:
        env.close()
    return rows


def format_trace(rows: list[dict]) -> str:
    head = "| step | t (s) | status | elbow to 0/pi (rad) | min abs det J_hat (m^2) | min theta_hat (m) | max abs vartheta_hat | gap (mm) | max abs tau (N m) |"
    lines = [head, "|" + "---:|" * 9]
    for r in rows:
        lines.append(
            f"| {r['step']} | {r['time']:.2f} | {r['status']} | {r['elbow_margin']:.3f} | {r['det_min']:.3g} | "
            f"{r['theta_hat_min']:.3f} | {r['vartheta_hat_max']:.3g} | {1e3 * r['gap']:.3g} | {r['torque_max']:.3g} |"
        )
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    EPISODES.add(parser, default=15, help="episodes per operator and setting (default 15)")
    SEED.add(parser, default=20_000, help="first seed (default 20000)")
    parser.add_argument(
        "--configs",
        default=",".join(DEFAULT_CONFIGS),
        help=f"comma-separated, from {list(CONFIGS)} (default: %(default)s)",
    )
    PLANT.add(parser, default="pymunk", help="the arms' plant (default: %(default)s)")
    DURATION.add(parser)
    QUICK.add(parser, help="2 episodes of 5 s per task (a smoke test)")
    OUT.add(parser, default="failures_out")
    BACKEND.add(parser)
    WORKERS.add(parser)
    NO_PROGRESS.add(parser)
    trace_group = parser.add_argument_group("trace one episode instead of the sweep")
    trace_group.add_argument(
        "--trace",
        metavar="OPERATOR",
        default=None,
        choices=TRACED,
        help="one of %(choices)s (the study's operators: zero, pd, the registered hostile ones; and proportional)",
    )
    ALPHA.add(trace_group, default=10.0)
    CONTROLLER.add(trace_group)
    KI.add(trace_group)
    trace_group.add_argument("--trace-config", default="paper", choices=list(CONFIGS))
    trace_group.add_argument("--every", type=int, default=10, help="agent steps between trace rows")


def run(args) -> int:
    if args.trace is not None:
        try:
            rows = trace(
                args.trace,
                alpha=args.alpha,
                seed=args.seed,
                controller=args.controller,
                KI=args.KI,
                config=args.trace_config,
                every=args.every,
                plant=args.plant,
            )
        except ValueError as exc:
            print(f"consensus-env failures: {exc}", file=sys.stderr)
            return 2
        print(f"target {rows[-1]['target']}, final status {rows[-1]['status']}, return {rows[-1]['return']:.3f}")
        print(format_trace(rows))
        return 0
    try:
        payload = failures(
            args.out,
            episodes=2 if args.quick else args.episodes,
            seed=args.seed,
            configs=tuple(c for c in args.configs.split(",") if c),
            plant=args.plant,
            duration=5.0 if args.quick else args.duration,
            backend=args.backend,
            workers=args.workers,
            progress=not args.no_progress,
        )
    except ValueError as exc:
        print(f"consensus-env failures: {exc}", file=sys.stderr)
        return 2
    print(format_markdown(payload["rows"]))
    return 1 if any(r["pays"] for r in payload["rows"]) else 0
