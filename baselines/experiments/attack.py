"""``consensus-env attack``: an optimising adversary that searches operator force signals for
the run that breaks the closed loop, or comes closest, on one cell or on every cell of the sweep.

    consensus-env attack --config robust --alpha 1 --arms 0,3 --signal both \\
        --generations 30 --popsize 12 --episodes 2 --seed 0 --out attack_robust
    consensus-env attack --sweep --arms-sets 0 0,1,2,3,4,5 --config robust \\
        --generations 10 --popsize 12 --episodes 2 --seed 0 --backend ray --out attack_sweep

    from baselines.experiments.attack import attack, attack_sweep
    report = attack(config="robust", alpha=1.0, arms=(0,), generations=5, out_dir="atk")
    summary = attack_sweep("atk_sweep", arms_sets=[(0,), range(6)], generations=5)

**One cell.**  :func:`attack` (from :mod:`baselines.experiments.attack_search`, which says what
the signals, the objective, the batched search, the pymunk confirmation and the resumable state
are): ``OUT/state.json``, ``OUT/report.json``, ``OUT/report.md`` and the worst signal's
recording ``OUT/worst``.

**Over the sweep.**  ``--sweep`` (:func:`attack_sweep`) runs that attack on every cell of
:func:`consensus_env.cell.sweep_cells` (``--alphas``, ``--KIs``) for each set of attacked arms
of ``--arms-sets``, every other setting the same for every cell; each cell is one task of
:func:`consensus_env.backends.run_cached` on ``--backend local|ray``, written into
``OUT/<cell_directory(cell, arms)>`` exactly as the single command writes ``OUT``, with one
summary, ``OUT/summary.json`` and ``OUT/summary.md``.  A second run into the same ``OUT``
reuses finished cells and resumes unfinished ones.
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
import time
from pathlib import Path

from consensus_env import backends
from consensus_env.cell import ALPHAS, DYNAMIC, KINEMATIC, KIS, Cell, sweep_cells
from consensus_env.files import atomic_write_text
from consensus_env.options import (
    ADDRESS,
    ALPHA,
    BACKEND,
    CONTROLLER,
    KI,
    NO_PROGRESS,
    OUT,
    SEED,
    WORKERS,
    arg_float_list,
    typed,
)
from consensus_env.scenarios import PAPER_NOISE

from ..arguments import DURATION, EPISODES, NETWORK, jsonable
from .attack_search import (
    FORMAT,
    SIGNALS,
    STATE,
    SignalPolicy,
    attack,
    attack_settings,
    check_arms,
    check_generations,
    format_markdown,
    load_config,
    search_cell,
)

__all__ = [
    "attack",
    "attack_sweep",
    "cell_directory",
    "check_alphas",
    "check_KIs",
    "check_arms_sets",
    "format_sweep_markdown",
    "SignalPolicy",
    "SIGNALS",
    "FORMAT",
    "STATE",
    "SUMMARY",
    "TASKS",
    "load_config",
    "format_markdown",
    "add_arguments",
    "run",
]


# --- the attack over the sweep -------------------------------------------------------------------------
#: A cell's settings that the sweep sets itself (from ``alphas``, ``KIs`` and ``arms_sets``) or that
#: are the sweep's own: not keywords of :func:`attack_sweep`.
_PER_CELL = ("alpha", "controller", "KI", "arms", "out_dir", "progress")
#: The sweep's summary files in its ``out_dir``: ``summary.json`` and ``summary.md``.
SUMMARY = "summary"
#: The sweep's task files (one per cell, :func:`consensus_env.backends.run_cached`), under ``out_dir``.
TASKS = "tasks"


def _check_values(name: str, values, check) -> tuple[float, ...]:
    if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
        raise ValueError(f"{name} must be a sequence of numbers, got {values!r}")
    values = tuple(values)
    for v in values:
        try:
            check(v)
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
    if len(set(values)) != len(values):
        raise ValueError(f"{name} must be distinct, got {list(values)!r}")
    return tuple(float(v) for v in values)


def check_alphas(alphas) -> tuple[float, ...]:
    """``alphas`` (the dynamic controller's cells) as floats if each is a valid alpha, once."""
    return _check_values("alphas", alphas, lambda a: Cell(DYNAMIC, a))


def check_KIs(KIs) -> tuple[float, ...]:
    """``KIs`` (the kinematic controller's cells at alpha = 0) as floats if each is a valid KI, once."""
    return _check_values("KIs", KIs, lambda k: Cell(KINEMATIC, 0.0, k))


def check_arms_sets(arms_sets) -> list[tuple[int, ...]]:
    """``arms_sets`` as tuples of arm indices: each a valid ``arms`` (:func:`attack`), distinct, at least one."""
    if isinstance(arms_sets, (str, bytes)) or not hasattr(arms_sets, "__iter__"):
        raise ValueError(
            f"arms_sets must be a sequence of arm-index sequences such as [(0,), (0, 1)], got {arms_sets!r}"
        )
    sets = []
    for arms in arms_sets:
        try:
            sets.append(check_arms(arms))
        except ValueError as exc:
            raise ValueError(f"arms_sets: {exc}") from None
    if not sets or len(set(sets)) != len(sets):
        raise ValueError(f"arms_sets must be distinct sets of arms, at least one, got {[list(a) for a in sets]!r}")
    return sets


def cell_directory(cell: Cell, arms) -> str:
    """The sub-directory of a sweep's ``out_dir`` that holds one cell's attack on ``arms``:
    ``dynamic_alpha-0.05_arms-0``, ``kinematic_alpha-0_KI-10_arms-0-1-2-3-4-5``."""
    return f"{cell.stem}_arms-" + "-".join(str(int(a)) for a in arms)


def _attack_task(task: dict) -> dict:
    """One cell of the sweep (a worker's task): its attack into ``task["dir"]``, its summary row."""
    report = search_cell(
        task["settings"], generations=task["generations"], out_dir=task["dir"], confirm=task["confirm"], progress=False
    )
    return _row(report)


def _row(report: dict) -> dict:
    """A cell's line of the sweep's summary, from its attack's report."""
    s, w, hist = report["settings"], report["worst"], report["history"]
    cell = Cell(s["controller"], s["alpha"], s["KI"])
    analytic = [] if w is None else w["episodes"]
    failing = [ep for ep in analytic if ep["failed"]]
    pymunk = report.get("pymunk")
    return jsonable(
        {
            "cell": cell.name,
            "controller": cell.controller,
            "alpha": cell.alpha,
            "KI": cell.KI,
            "arms": s["arms"],
            "generations": len(hist),
            "episodes": int(sum(g["episodes"] for g in hist)),
            "failures": int(sum(g["failures"] for g in hist)),
            "first_failure_generation": next((g["generation"] for g in hist if g["failures"]), None),
            "worst_score": None if w is None else w["score"],
            "least_margin": min((ep["min_margin"] for ep in analytic), default=None),
            "first_check": min(failing, key=lambda ep: ep["time"])["failure"] if failing else None,
            "pymunk": None
            if pymunk is None
            else [{k: ep[k] for k in ("seed", "failed", "status", "failure", "time", "min_margin")} for ep in pymunk],
            "wall_search": report["wall_search"],
            "wall_confirm": report.get("wall_confirm"),
        }
    )


def attack_sweep(
    out_dir,
    *,
    alphas=ALPHAS,
    KIs=KIS,
    arms_sets=((0,),),
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = False,
    **settings,
) -> dict:
    """The attack (:func:`attack`) on every cell of the sweep
    (:func:`consensus_env.cell.sweep_cells` of ``alphas`` and ``KIs``) for each set of attacked
    arms of ``arms_sets``; returns the summary (also ``out_dir/summary.json`` and ``.md``).

    ``settings`` are :func:`attack`'s other keywords (``config``, ``network``, ``signal``,
    ``generations``, ``popsize``, ``episodes``, ``seed``, ``confirm``, ...; its defaults), the same
    for every cell.  Each cell's attack is one task of :func:`consensus_env.backends.run_cached`
    on ``backend`` (``workers``, ``address``) and writes what :func:`attack` writes into
    ``out_dir/<cell_directory(cell, arms)>``; its task file ``out_dir/tasks/<that name>.json``
    holds its directory's name, its settings (the configuration's fields resolved), ``generations``
    and ``confirm``.
    A run into the same ``out_dir`` reuses every cell whose task file matches and whose report
    is there, and resumes the others from their ``state.json`` (more generations continue a
    finished search).  The workers write the cells' directories, so with a Ray cluster of
    several machines ``out_dir`` must be a path every node shares."""
    params = inspect.signature(attack).parameters
    unknown = sorted(k for k in settings if k not in params or k in _PER_CELL)
    if unknown:
        raise TypeError(
            f"attack_sweep() got unexpected keyword argument(s) {unknown} (the cells come from alphas, KIs "
            "and arms_sets; the rest are attack()'s keywords)"
        )
    backends.check_options(backend, workers, address)
    out = backends.check_output_dir(out_dir, "out_dir")
    cells = sweep_cells(check_alphas(alphas), check_KIs(KIs))
    if not cells:
        raise ValueError(f"alphas and KIs give no cell of the sweep, got alphas={alphas!r}, KIs={KIs!r}")
    arms_sets = check_arms_sets(arms_sets)
    kw = {k: p.default for k, p in params.items() if k not in _PER_CELL}
    kw.update(settings)
    generations, confirm = check_generations(kw.pop("generations")), kw.pop("confirm")
    if not isinstance(confirm, bool):
        raise ValueError(f"confirm must be True or False, got {confirm!r}")
    tasks = {}
    for arms in arms_sets:
        for cell in cells:
            s = attack_settings(**kw, alpha=cell.alpha, controller=cell.controller, KI=cell.KI, arms=arms)
            name = cell_directory(cell, arms)
            tasks[name] = {"name": name, "settings": s, "generations": generations, "confirm": confirm}
    for name, task in tasks.items():  # a cell's directory holding another attack is refused before any work
        state = out / name / STATE
        if state.is_file() and json.loads(state.read_text(encoding="utf-8")).get("settings") != task["settings"]:
            raise ValueError(f"out_dir: {state} holds another attack's state; choose another out_dir or delete it")
    out = backends.prepare_output_dir(out, "out_dir")
    for name in tasks:
        if (out / name).is_dir():
            backends.remove_stale_temporaries(out / name)
    t0 = time.perf_counter()
    rows, computed = backends.run_cached(
        _attack_task,
        tasks,
        out / TASKS,
        unpack=lambda task, data: (
            data["result"] if data.get("task") == task and (out / task["name"] / "report.json").is_file() else None
        ),
        send=lambda name, task: {**task, "dir": str((out / name).resolve())},
        progress=progress,
        desc="attack",
        unit="cell",
        backend=backend,
        workers=workers,
        address=address,
    )
    common = {
        k: v
        for k, v in next(iter(tasks.values()))["settings"].items()
        if k not in ("alpha", "controller", "KI", "arms")
    }
    summary = {
        "settings": {
            **common,
            "generations": generations,
            "confirm": confirm,
            "alphas": [c.alpha for c in cells if c.controller == DYNAMIC],
            "KIs": [c.KI for c in cells if c.controller == KINEMATIC],
            "arms_sets": [list(a) for a in arms_sets],
            "backend": backend,
        },
        "cells": [
            {
                "dir": name,
                **row,
                "replay": None
                if row["pymunk"] is None
                else f"consensus-env replay {Path(out_dir) / name / 'worst'} --check",
            }
            for name, row in rows.items()
        ],
        "computed": computed,
        "wall": time.perf_counter() - t0,
    }
    atomic_write_text(out / f"{SUMMARY}.json", json.dumps(summary, indent=1) + "\n")
    atomic_write_text(out / f"{SUMMARY}.md", format_sweep_markdown(summary))
    return summary


def _pymunk_text(eps) -> str:
    if eps is None:
        return "-"
    if not any(ep["failed"] for ep in eps):
        return "ok"
    return ", ".join(f"{ep['status']} {ep['failure']} {ep['time']:.1f} s" if ep["failed"] else "ok" for ep in eps)


def format_sweep_markdown(summary: dict) -> str:
    """The sweep's table: one line per cell and set of arms."""
    s = summary["settings"]
    lines = [
        f"# Attack over the sweep on {s['config']} ({s['config_fields']}), signal {s['signal']}, network {s['network']}",
        "",
        f"{s['generations']} generations x {s['popsize']} candidates x {s['episodes']} episodes "
        f"({s['duration']:g} s each, seed {s['seed']}) per cell on the analytic plant; the worst signal of each "
        + ("rerun on pymunk." if s["confirm"] else "cell not rerun on pymunk (no confirmation)."),
        "",
        "| cell | arms | episodes | failures | least margin | first check fired | pymunk |",
        "|---|---|---:|---:|---:|---|---|",
    ]
    for r in summary["cells"]:
        gen = "" if r["first_failure_generation"] is None else f" (gen {r['first_failure_generation']})"
        margin = "-" if r["least_margin"] is None else f"{r['least_margin']:.3f}"
        lines.append(
            f"| {r['cell']} | {','.join(str(a) for a in r['arms'])} | {r['episodes']} | {r['failures']}{gen} | "
            f"{margin} | {r['first_check'] or '-'} | {_pymunk_text(r['pymunk'])} |"
        )
    lines += [
        "",
        "Failures: failed analytic episodes of the search (the generation of the first). Least margin and first "
        "check: the worst signal's analytic episodes (0 when one failed; the check of its earliest failure). "
        "pymunk: the worst signal rerun there, per episode.",
    ]
    replays = [r["replay"] for r in summary["cells"] if r["replay"]]
    if replays:
        lines += ["", "Replays:", ""] + [f"    {c}" for c in replays]
    return "\n".join(lines) + "\n"


# --- command line -----------------------------------------------------------------------------------
def _parse_arms(text: str) -> tuple[int, ...]:
    return tuple(int(a) for a in text.split(",")) if text.strip() else ()


#: The single attack's cell and arms when neither is given (the defaults of :func:`attack`).
_ONE_CELL = {"alpha": "--alpha", "controller": "--controller", "KI": "--KI", "arms": "--arms"}
#: The options of the sweep only.
_SWEEP_ONLY = {
    "alphas": "--alphas",
    "KIs": "--KIs",
    "arms_sets": "--arms-sets",
    "backend": "--backend",
    "workers": "--workers",
    "address": "--address",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = inspect.signature(attack).parameters
    parser.add_argument("--config", default="robust", help="paper, robust, or a JSON file of Scenario fields")
    ALPHA.add(parser, default=None, help=ALPHA.kwargs["help"] + f" (default {defaults['alpha'].default:g}; one cell)")
    CONTROLLER.add(
        parser, default=None, help=f"embedded controller (default {defaults['controller'].default}; one cell)"
    )
    KI.add(parser)
    NETWORK.add(parser)
    parser.add_argument(
        "--arms",
        default=None,
        help="attacked arms, comma-separated 0-based indices (e.g. 0,3; default 0; one cell)",
    )
    parser.add_argument("--signal", choices=SIGNALS, default="both")
    parser.add_argument("--segments", type=int, default=15, help="piecewise-constant segments per episode")
    parser.add_argument("--generations", type=int, default=30)
    parser.add_argument("--popsize", type=int, default=12)
    EPISODES.add(parser, default=2, help="episodes (seeds) per candidate")
    SEED.add(parser, default=0)
    parser.add_argument("--sigma0", type=float, default=0.5, help="CMA-ES initial step size")
    parser.add_argument("--engage-time", type=float, default=10.0)
    DURATION.add(parser, default=30.0)
    parser.add_argument("--no-noise", action="store_true", help="no measurement noise (default: the paper's)")
    parser.add_argument("--set", metavar="NAME=VALUE", action="append", default=[], help="a Scenario field change")
    OUT.add(
        parser,
        required=True,
        help="output directory (state, report, the worst signal's recording; with --sweep one sub-directory "
        "per cell and the summary)",
    )
    parser.add_argument("--no-confirm", action="store_true", help="skip the pymunk confirmation and recording")
    sweep = parser.add_argument_group("the attack over the sweep")
    sweep.add_argument(
        "--sweep",
        action="store_true",
        help="attack every cell of the sweep (the dynamic controller at each of --alphas, the kinematic one at "
        "alpha = 0 at each of --KIs) for each of --arms-sets, each cell in OUT/<cell>, with OUT/summary.json "
        "and .md; a second run reuses finished cells and resumes the others",
    )
    sweep.add_argument(
        "--alphas",
        type=arg_float_list("--alphas", check_alphas),
        default=None,
        metavar="A,A,...",
        help=f"the sweep's alphas (default {','.join(f'{a:g}' for a in ALPHAS)})",
    )
    sweep.add_argument(
        "--KIs",
        type=arg_float_list("--KIs", check_KIs),
        default=None,
        metavar="K,K,...",
        help=f"the sweep's kinematic KIs (default {','.join(f'{k:g}' for k in KIS)}; '' for none)",
    )
    sweep.add_argument(
        "--arms-sets",
        nargs="+",
        type=typed("--arms-sets", _parse_arms, "comma-separated arm indices", check_arms),
        default=None,
        metavar="ARMS",
        help="the sets of attacked arms, each comma-separated (e.g. 0 0,1,2,3,4,5; default 0)",
    )
    BACKEND.add(sweep, default=None)
    WORKERS.add(sweep)
    ADDRESS.add(sweep)
    NO_PROGRESS.add(sweep, help="hide the progress (the sweep's bar, the single attack's generations)")


def _common(args: argparse.Namespace) -> dict:
    """The keywords of :func:`attack` that the command line sets for one cell and for the sweep."""
    from consensus_env.options import parse_set

    fields = {**load_config(args.config), **parse_set(args.set)}
    return dict(
        config=fields if args.set else args.config,
        network=args.network,
        signal=args.signal,
        segments=args.segments,
        generations=args.generations,
        popsize=args.popsize,
        episodes=args.episodes,
        seed=args.seed,
        sigma0=args.sigma0,
        engage_time=args.engage_time,
        duration=args.duration,
        noise=None if args.no_noise else PAPER_NOISE,
        confirm=not args.no_confirm,
    )


def run(args: argparse.Namespace) -> int:
    prog = "consensus-env attack"
    try:
        if args.sweep:
            given = [flag for dest, flag in _ONE_CELL.items() if getattr(args, dest) is not None]
            if given:
                raise ValueError(
                    f"{', '.join(given)} set(s) one cell's attack; with --sweep the cells come from --alphas, --KIs "
                    "and --arms-sets"
                )
            try:
                arms_sets = check_arms_sets(args.arms_sets or ((0,),))
            except ValueError as exc:
                raise ValueError(f"--arms-sets: {exc}") from None
            sweep_kw = dict(
                alphas=ALPHAS if args.alphas is None else args.alphas,
                KIs=KIS if args.KIs is None else args.KIs,
            )
            if not sweep_cells(**sweep_kw):
                raise ValueError("--alphas and --KIs give no cell of the sweep")
            backend = args.backend or "local"
            try:
                backends.check_options(backend, args.workers, args.address)
            except ValueError as exc:
                raise ValueError(f"--backend, --workers, --address: {exc}") from None
            summary = attack_sweep(
                args.out,
                **sweep_kw,
                arms_sets=arms_sets,
                backend=backend,
                workers=args.workers,
                address=args.address,
                progress=not args.no_progress,
                **_common(args),
            )
            print(format_sweep_markdown(summary))
            return 0
        given = [flag for dest, flag in _SWEEP_ONLY.items() if getattr(args, dest) is not None]
        if given:
            raise ValueError(f"{', '.join(given)}: only with --sweep (the attack over the sweep)")
        defaults = inspect.signature(attack).parameters
        report = attack(
            alpha=defaults["alpha"].default if args.alpha is None else args.alpha,
            controller=defaults["controller"].default if args.controller is None else args.controller,
            KI=args.KI,
            arms=defaults["arms"].default if args.arms is None else _parse_arms(str(args.arms)),
            out_dir=args.out,
            progress=not args.no_progress,
            **_common(args),
        )
    except ImportError as exc:
        print(f"{prog}: needs cma and minari (pip install 'consensus_env[attack]'): {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    print(format_markdown(report))
    return 0
