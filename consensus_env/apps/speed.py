"""``consensus-env speed``: every layer's cost against the bare pymunk world, in one run.

The floor is the bare world: the same pymunk space the scenario builds (same arms, iterations
and substeps), stepped for one control period with fixed torques and nothing else.  Every other
row is timed in the same process (warm-up, then the median of several repeats) and reported in
microseconds and as a ratio to its floor.

The analytic plant (``plant="analytic"``) has rows of its own: its bare batched world
(:meth:`~consensus_env.plants.analytic.AnalyticWorld.step_bare`, floor: the pymunk bare world)
and the vector env on it (floor: the analytic bare world of the same size), per world and
control period for ``N`` = 1 to 4096 worlds.  Rows per world and control period are also shown
as throughput (world-periods per second).  Targets are printed beside the ratios; no test
asserts a time.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time

import numpy as np

from .. import _kernels
from ..cell import KINEMATIC
from ..envs.gym_env import OperatorEnv
from ..envs.registration import GYM_ID
from ..options import JSON, QUICK
from ..physics import World
from ..plants.analytic import AnalyticWorld
from ..scenarios import paper_scenario, tiled_scenario
from ..simulation import ClosedLoop

__all__ = ["measure", "run_benchmark", "add_arguments", "run", "ANALYTIC_SIZES"]

#: World counts of the analytic plant's cost table.
ANALYTIC_SIZES = (1, 4, 16, 64, 256, 1024, 4096)


def measure(fn, *, number: int, repeats: int = 5, warmup: int | None = None) -> float:
    """Median over ``repeats`` of the mean time of ``number`` calls of ``fn``, in microseconds."""
    for _ in range(number if warmup is None else warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times) * 1e6


def _bare(scenario, number, repeats):
    world = World(
        scenario.arms, scenario.q0, dt=scenario.dt, substeps=scenario.substeps, iterations=scenario.iterations
    )
    tau = np.tile([[0.5, -0.2]], (scenario.n, 1))
    return measure(lambda: world.step_bare(tau), number=number, repeats=repeats)


def _loop(scenario, number, repeats, force=True):
    loop = ClosedLoop(scenario, seed=0)
    F = np.zeros((scenario.n, 2))
    F[0] = (8.0, 4.0)
    for _ in range(2000):  # past the 0.5 s delay start-up, into the steady regime
        loop.step(F)
    return measure(lambda: loop.step(F if force else None), number=number, repeats=repeats)


def run_benchmark(*, quick: bool = False, progress: bool = True) -> dict:
    """Measure every row and return ``{"rows": [...], "targets": [...], "machine": {...}}``."""
    import gymnasium as gym

    from ..envs import parallel_env

    reps = 3 if quick else 5
    k = 200 if quick else 1000
    rows: list[dict] = []

    def add(name, us, floor_name, floor_us, per=""):
        rows.append(
            {
                "name": name,
                "us": us,
                "floor": floor_name,
                "floor_us": floor_us,
                "ratio": us / floor_us if floor_us else None,
                "per": per,
            }
        )
        if progress:
            print(f"  {name:<52} {us:10.1f} us  x{us / floor_us:5.2f}", file=sys.stderr)

    sc = paper_scenario()
    bare6 = _bare(sc, k, reps)
    add("bare world (n=6)", bare6, "bare world (n=6)", bare6, "control period")
    dyn = _loop(sc, k, reps)
    add("ClosedLoop.step, dynamic (n=6)", dyn, "bare world (n=6)", bare6, "control period")
    kin = _loop(sc.replace(controller=KINEMATIC, alpha=0.0), k, reps)
    add("ClosedLoop.step, kinematic (n=6)", kin, "bare world (n=6)", bare6, "control period")

    # agent steps: action_period / dt control periods each
    penv = parallel_env()
    penv.reset(seed=0)
    periods = penv.config.periods_per_action
    act = {a: np.array([0.3, 0.2], dtype=np.float32) for a in penv.possible_agents}

    def pstep():
        if not penv.agents:
            penv.reset()
        penv.step(act)

    ka = max(20, k // 10)
    par = measure(pstep, number=ka, repeats=reps)
    add(
        f"ParallelEnv.step ({periods} control periods)",
        par,
        f"{periods} x ClosedLoop.step",
        periods * dyn,
        "agent step",
    )
    genv = gym.make(GYM_ID)
    genv.reset(seed=0)
    a1 = np.array([0.3, 0.2], dtype=np.float32)

    def gstep():
        _, _, term, trunc, _ = genv.step(a1)
        if term or trunc:
            genv.reset()

    gy = measure(gstep, number=ka, repeats=reps)
    add(
        f"gymnasium.make({GYM_ID.split('/')[-1]}).step ({periods} periods)",
        gy,
        f"{periods} x ClosedLoop.step",
        periods * dyn,
        "agent step",
    )

    # reset with the default warm-up (cached) against simulating that warm-up
    unwrapped = genv.unwrapped
    assert isinstance(unwrapped, OperatorEnv)  # what GYM_ID makes
    engage = unwrapped.config.engage_steps
    rs = measure(lambda: genv.reset(), number=max(5, k // 50), repeats=reps)
    warm_loop = ClosedLoop(sc, seed=0)
    t0 = time.perf_counter()
    for _ in range(engage):
        warm_loop.step()
    warm_us = (time.perf_counter() - t0) * 1e6
    add("reset() (default 10 s warm-up, cached)", rs, f"simulating the warm-up ({engage} periods)", warm_us, "reset")
    genv.close()
    penv.close()

    # vector env: per world and control period
    for N in (8, 32):
        venv = gym.make_vec(GYM_ID, num_envs=N, vectorization_mode="vector_entry_point")
        venv.reset(seed=0)
        acts = np.tile(a1, (N, 1))
        kv = max(5, k // (10 * N) * 4) if not quick else 5
        us = measure(lambda venv=venv, acts=acts: venv.step(acts), number=kv, repeats=reps)
        add(
            f"vector env N={N}, per world and control period",
            us / (N * periods),
            "bare world (n=6)",
            bare6,
            "world x control period",
        )
        venv.close()

    # the analytic plant: bare batched world and vector env, per world and control period
    analytic = {}
    for N in ANALYTIC_SIZES:
        bare_us = _analytic_bare(sc, N, quick)
        add(
            f"analytic bare world N={N}, per world and control period",
            bare_us,
            "bare world (n=6)",
            bare6,
            "world x control period",
        )
        venv = gym.make_vec(GYM_ID, num_envs=N, vectorization_mode="vector_entry_point", plant="analytic")
        venv.reset(seed=0)
        acts = np.tile(a1, (N, 1))
        number, repeats = _vector_budget(N, quick)
        us = measure(lambda venv=venv, acts=acts: venv.step(acts), number=number, repeats=repeats, warmup=1) / (
            N * periods
        )
        add(
            f"vector env N={N} (analytic plant), per world and control period",
            us,
            f"analytic bare world N={N}, per world and control period",
            bare_us,
            "world x control period",
        )
        analytic[N] = us
        venv.close()
    if _kernels.AVAILABLE:
        N = 1024
        threaded = _analytic_bare(sc, N, quick, parallel=True)
        add(
            f"analytic bare world N={N} threaded (parallel=True), per world and control period",
            threaded,
            f"analytic bare world N={N}, per world and control period",
            next(r["us"] for r in rows if r["name"] == f"analytic bare world N={N}, per world and control period"),
            "world x control period",
        )

    # scaling with the number of arms (ring networks, Table I repeated)
    scaling = {}
    for n in (6, 12, 24, 48):
        scn = tiled_scenario(n)
        kn = max(50, k * 6 // n)
        b = _bare(scn, kn, reps)
        c = _loop(scn, kn, reps)
        scaling[n] = (c, b)
        add(f"bare world (n={n}, ring)", b, f"bare world (n={n}, ring)", b, "control period")
        add(f"ClosedLoop.step (n={n}, ring)", c, f"bare world (n={n}, ring)", b, "control period")

    # MuJoCo's Reacher-v5, the per-arm reference users know
    reacher = None
    try:
        renv = gym.make("Reacher-v5")
        renv.reset(seed=0)
        ra = renv.action_space.sample()

        def rstep():
            _, _, term, trunc, _ = renv.step(ra)
            if term or trunc:
                renv.reset()

        reacher = measure(rstep, number=k, repeats=reps)
        renv.close()
        add("gymnasium Reacher-v5 step (MuJoCo, 1 arm)", reacher, "Reacher-v5 step", reacher, "step")
    except Exception as exc:  # noqa: BLE001 - mujoco missing or broken: report, do not fail
        if progress:
            print(f"  Reacher-v5 not measured: {type(exc).__name__}: {exc}", file=sys.stderr)

    c6, b6 = scaling[6]
    c48, b48 = scaling[48]
    targets = [
        {"target": "ClosedLoop.step (n=6, dynamic) <= 4x bare world", "value": dyn / bare6, "limit": 4.0},
        {"target": "n=48 ClosedLoop.step <= 2x its bare world", "value": c48 / b48, "limit": 2.0},
        {"target": "cost growth 6->48 arms <= bare world's growth", "value": (c48 / c6) / (b48 / b6), "limit": 1.0},
        {
            "target": "vector env N=32 per world-period <= 2x bare world",
            "value": next(r["ratio"] for r in rows if r["name"].startswith("vector env N=32")),
            "limit": 2.0,
        },
        {"target": "ParallelEnv agent step <= 1.2x its ClosedLoop.steps", "value": par / (periods * dyn), "limit": 1.2},
        {"target": "Gymnasium agent step <= 1.2x its ClosedLoop.steps", "value": gy / (periods * dyn), "limit": 1.2},
        {"target": "reset() <= 0.1x simulating the warm-up", "value": rs / warm_us, "limit": 0.1},
    ]
    pymunk32 = next(r["us"] for r in rows if r["name"].startswith("vector env N=32,"))
    targets += [
        {
            "target": "analytic vector env N=1024: >= 100,000 world-periods/s (<= 10 us each)",
            "value": analytic[1024],
            "limit": 10.0,
        },
        {
            "target": "analytic vector env N=1024 per world-period <= 0.1x pymunk vector env N=32",
            "value": analytic[1024] / pymunk32,
            "limit": 0.1,
        },
    ]
    if reacher is not None:
        targets.append(
            {"target": "per arm: our control period < one Reacher-v5 step", "value": (dyn / 6) / reacher, "limit": 1.0}
        )
    for t in targets:
        t["met"] = bool(t["value"] <= t["limit"])
    return {"rows": rows, "targets": targets, "machine": machine_info(), "quick": quick}


def _analytic_bare(scenario, N: int, quick: bool, parallel: bool = False) -> float:
    """Microseconds per world and control period of ``AnalyticWorld.step_bare`` with ``N`` worlds."""
    world = AnalyticWorld(
        scenario.arms,
        np.broadcast_to(scenario.q0, (N, scenario.n, 2)),
        dt=scenario.dt,
        substeps=scenario.substeps,
        parallel=parallel,
    )
    tau = np.tile([[0.5, -0.2]], (world.N, 1))
    number = max(3, (2000 if quick else 20000) // N)
    return measure(lambda: world.step_bare(tau), number=number, repeats=3 if quick else 5) / N


def _vector_budget(N: int, quick: bool) -> tuple[int, int]:
    """(calls per repeat, repeats) of a vector env step with ``N`` worlds: about the same number of
    world-steps for every ``N``, at least one call of each of three repeats."""
    number = max(1, (40 if quick else 400) // N)
    return number, 3


def machine_info() -> dict:
    import gymnasium
    import pettingzoo
    import pymunk

    info = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.machine(),
        "cpus": __import__("os").cpu_count(),
        "numpy": np.__version__,
        "pymunk": pymunk.version,
        "gymnasium": gymnasium.__version__,
        "pettingzoo": pettingzoo.__version__,
        "kernels": _kernels.backend(),
    }
    if _kernels.AVAILABLE:
        import numba

        info["numba"] = numba.__version__
    try:
        import mujoco

        info["mujoco"] = mujoco.__version__
    except ImportError:
        pass
    return info


def format_table(result: dict) -> str:
    lines = ["| what | per | us | floor | ratio |", "|---|---|---:|---|---:|"]
    for r in result["rows"]:
        lines.append(f"| {r['name']} | {r['per']} | {r['us']:.1f} | {r['floor']} | {r['ratio']:.2f} |")
    rates = [r for r in result["rows"] if r["per"] == "world x control period"]
    if rates:
        lines += ["", "| throughput | world-periods/s |", "|---|---:|"]
        lines += [
            f"| {r['name'].replace(', per world and control period', '')} | {1e6 / r['us']:,.0f} |" for r in rates
        ]
    lines += ["", "| target | measured | limit | met |", "|---|---:|---:|---|"]
    for t in result["targets"]:
        lines.append(f"| {t['target']} | {t['value']:.3f} | {t['limit']:g} | {'yes' if t['met'] else 'NO'} |")
    m = result["machine"]
    lines += ["", "Machine: " + ", ".join(f"{k} {v}" for k, v in m.items())]
    return "\n".join(lines)


def training_rows(quick: bool = False) -> list[dict]:
    """PPO end to end on the analytic plant against PPO on a zero-cost env with the same spaces
    and settings, measured in this run (needs the ``train`` extra; see
    :mod:`baselines.training.throughput`, imported only here)."""
    from baselines.training.throughput import training_throughput

    rollouts = 1 if quick else 3
    return training_throughput(plant="analytic", rollouts=rollouts) + training_throughput(
        plant="analytic", rollouts=rollouts, substeps=1
    )


def format_training(rows: list[dict]) -> str:
    lines = [
        "| PPO (n_envs, n_steps, batch), plant substeps | operator env, analytic plant (agent steps/s) | zero-cost env (steps/s) "
        "| ratio | target |",
        "|---|---:|---:|---:|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['n_envs']}, {r['n_steps']}, {r['batch_size']}, {r['substeps']} | {r['env_steps_per_s']:.0f} | "
            f"{r['zero_cost_steps_per_s']:.0f} | {r['ratio']:.2f} | >= 0.5: {'yes' if r['ratio'] >= 0.5 else 'NO'} |"
        )
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    JSON.add(parser, help="print one JSON object instead of the table")
    QUICK.add(parser, help="fewer iterations (a smoke test; noisier ratios)")
    parser.add_argument(
        "--training",
        action="store_true",
        help="also measure PPO end to end on the analytic plant against a zero-cost env (needs the train extra)",
    )


def run(args: argparse.Namespace) -> int:
    result = run_benchmark(quick=args.quick, progress=not args.json)
    if args.training:
        result["training"] = training_rows(args.quick)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(format_table(result))
        if args.training:
            print()
            print(format_training(result["training"]))
    return 0
