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

from ..arguments import jsonable
from .attack_config import (  # noqa: F401 - re-exported
    ONE_CELL,
    SWEEP_ONLY,
    AttackConfig,
    add_config_arguments,
    check_alphas,
    check_arms_sets,
    check_KIs,
    config_from_args,
)
from .attack_search import (
    FORMAT,
    SIGNALS,
    STATE,
    SignalPolicy,
    attack,
    attack_settings,
    check_arms,  # noqa: F401 - re-exported
    check_generations,
    format_markdown,
    load_config,
    search_cell,
)

__all__ = [
    "AttackConfig",
    "config_from_args",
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
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``consensus-env attack``: the fields of :class:`AttackConfig`, the sweep's own in
    the group "the attack over the sweep"."""
    add_config_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """One cell's attack, or with ``--sweep`` the attack over the sweep, of the record of ``args``;
    print its report or summary.  Exit 2 on a usage problem or a missing dependency."""
    prog = "consensus-env attack"
    cfg = config_from_args(args)
    try:
        if cfg.sweep:
            print(format_sweep_markdown(attack_sweep(**cfg.kwargs())))
            return 0
        report = attack(**cfg.kwargs())
    except ImportError as exc:
        print(f"{prog}: needs cma and minari (pip install 'consensus_env[attack]'): {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    print(format_markdown(report))
    return 0
