"""``consensus-env networks``: what the network models do to the paper's closed loop.

Four studies on the paper's Sec. V scenario (six Table I arms on the reconstructed graph),
each a function returning plain numbers and a figure writer, shown in ``docs/networks.md``:

* :func:`alpha0_study` -- alpha = 0, delays jittering in 0.3-0.7 s with 20 % Bernoulli loss
  (preset ``"lossy"``) against the paper's constant 0.5 s: the spread of the arms, and where the
  PD operator (:class:`~consensus_env.simulation.PDOperator`) moves the consensus;
* :func:`alpha10_study` -- alpha = 10, no input: the final value's deviation from Theorem 1's
  constant-delay prediction as the jitter (``Jitter(0.5 - h, 0.5 + h)``) and the loss rate grow,
  and the error of the mean-age heuristic
  (:meth:`~consensus_env.network.Network.mean_age_consensus`), for both delay histories;
* :func:`switching_study` -- alpha = 0 on three graphs, none with a directed spanning tree, whose
  union is the paper's graph (preset ``"switching"``, and random rounds);
* :func:`effort_study` -- what each network preset costs the paper's PD operator: its effort
  ``int ||F||^2 dt``, the shift it buys and the effort per squared metre of shift, against the
  paper's network, at several alpha.

Each study is a set of cells, one simulation each (:func:`study_tasks`: alpha0's four runs,
alpha10's rows, switching's three networks, effort's (alpha, preset) rows), computed by
:func:`cell_task` and put back together by :func:`assemble`; a study function is its cells
computed in turn.  The command runs every cell of the chosen studies as one task of
:func:`consensus_env.backends.run_cached` (``--backend local|ray``, ``--workers``,
``--address``), cached in ``OUT/cells/<study>_<cell>.json`` with the task it was made from, so
a second run into the same ``--out`` reuses every cell whose settings did not change (another
``--plant`` or ``--quick`` recomputes) and an interrupted run resumes.  The command's options
are the fields of :class:`NetworksConfig` (:mod:`consensus_env.apps.networks_config`).

Usage::

    consensus-env networks                    # all four, figures into docs/img/, cells in docs/img/cells/
    consensus-env networks --study alpha10 --plant analytic --out /tmp/img --workers 2
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import backends
from ..files import agg_figure
from ..network import Bernoulli, Jitter, Network, SwitchingNetwork, paper_split
from ..options import add_fields
from ..scenarios import PLANTS, paper_scenario
from ..simulation import PDOperator, simulate
from .networks_config import DEFAULT_OUT, STUDIES, NetworksConfig, config_from_args

__all__ = [
    "alpha0_study",
    "alpha10_study",
    "switching_study",
    "effort_study",
    "STUDIES",
    "study_tasks",
    "cell_task",
    "assemble",
    "quick_settings",
    "run_studies",
    "add_arguments",
    "run",
    "NetworksConfig",
    "config_from_args",
    "DEFAULT_OUT",
]


def _spread(x: np.ndarray) -> np.ndarray:
    """Largest distance (m) of an arm from the arms' mean, per sample."""
    return np.linalg.norm(x - x.mean(axis=-2, keepdims=True), axis=-1).max(axis=-1)


def _settled(t: np.ndarray, s: np.ndarray, level: float) -> float | None:
    """The time from which ``s`` stays below ``level`` to the end of the run (None: not at the end)."""
    above = np.flatnonzero(s >= level)
    if not above.size:
        return float(t[0])
    return None if above[-1] == s.size - 1 else float(t[above[-1] + 1])


def _plain(v):
    """``v`` with numpy arrays as (nested) lists and numpy scalars as Python numbers: what a cell
    of the sweep runner stores as JSON, and what it reads back exactly (floats round-trip)."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


# --- the studies' cells: one simulation each, JSON-able results ---------------------------------------
#: alpha0's networks: cell key -> (table label, builder).
ALPHA0_NETWORKS = {
    "constant": ("constant 0.5 s", lambda: Network.paper()),
    "lossy": ("jitter 0.3-0.7 s, 20 % loss", lambda: Network.preset("lossy")),
}
#: alpha0's operators: cell key -> (table label, builder).
ALPHA0_OPERATORS = {"free": ("free", lambda: None), "pd": ("PD operator", lambda: PDOperator())}
#: switching's networks: cell key -> (table label, builder).
SWITCHING_NETWORKS = {
    "fixed": ("fixed paper graph", lambda: Network.paper()),
    "sequence": ("switching, 1 s each in turn", lambda: Network.preset("switching")),
    "random": (
        "switching, random rounds 0.5-1.5 s",
        lambda: SwitchingNetwork([(W, 0.5) for W in paper_split()], 0.5, order="random", max_dwell=1.5),
    ),
}


def alpha0_cell(plant: str, duration: float, network: str, operator: str) -> dict:
    """One run of :func:`alpha0_study`: ``network`` and ``operator`` are keys of
    :data:`ALPHA0_NETWORKS` and :data:`ALPHA0_OPERATORS`."""
    sc = paper_scenario(alpha=0.0, plant=plant).replace(network=ALPHA0_NETWORKS[network][1]())
    tr = simulate(sc, duration, operator=ALPHA0_OPERATORS[operator][1](), record_every=20)
    return _plain(
        dict(
            t=tr.t,
            spread=_spread(tr.x),
            mean=tr.x.mean(axis=1),
            status=tr.status,
            final=tr.final_mean,
            final_spread=float(_spread(tr.x[-1])),
        )
    )


def alpha10_cell(plant: str, duration: float, history: str, kind: str, value: float, periods: int, runs: int) -> dict:
    """One row of :func:`alpha10_study`: ``kind`` ``"jitter"`` (``value`` the half-width h, s)
    or ``"loss"`` (``value`` the Bernoulli rate)."""
    if kind == "jitter":
        net = Network.paper(delay=Jitter(0.5 - value, 0.5 + value) if value > 0 else 0.5, history=history)
    else:
        net = Network.paper(loss=Bernoulli(value) if value > 0 else None, history=history)
    const = Network.paper(history=history)
    tr = simulate(paper_scenario(plant=plant).replace(network=net), duration, record_every=200)
    c = tr.x[-1].mean(axis=0)
    ages = net.mean_ages(periods)
    heuristic = net.mean_age_consensus(tr.xo0, ages, periods=periods, runs=runs)
    return _plain(
        dict(
            history=history,
            kind=kind,
            value=value,
            status=tr.status,
            deviation=float(np.linalg.norm(c - const.predicted_consensus(tr.xo0))),
            heuristic_error=float(np.linalg.norm(c - heuristic)),
            mean_age=float(ages[net.weights > 0].mean()),
            spread=float(_spread(tr.x[-1])),
        )
    )


def switching_cell(plant: str, duration: float, network: str) -> dict:
    """One run of :func:`switching_study`: ``network`` a key of :data:`SWITCHING_NETWORKS`."""
    sc = paper_scenario(alpha=0.0, plant=plant).replace(network=SWITCHING_NETWORKS[network][1]())
    tr = simulate(sc, duration, record_every=20)
    s = _spread(tr.x)
    return _plain(
        dict(t=tr.t, spread=s, status=tr.status, final_spread=float(s[-1]), time_below_1mm=_settled(tr.t, s, 1e-3))
    )


def effort_cell(plant: str, duration: float, alpha: float, network: str, seed: int) -> dict:
    """One row of :func:`effort_study` but its ratio: the PD operator on the preset ``network``."""
    op = PDOperator()
    sc = paper_scenario(alpha=alpha, plant=plant, network=Network.preset(network))
    tr = simulate(sc, duration, op, seed=seed)
    f2 = np.sum(tr.force[1:, op.robot] ** 2, axis=-1)
    effort = float(np.sum(f2) * sc.dt)
    c = tr.x.mean(axis=1)
    k0 = int(round(op.start / sc.dt))
    shift = float(np.hypot(*(c[-1] - c[min(k0, len(c) - 1)])))
    per = effort / shift**2 if shift > 0 else float("inf")
    return _plain(
        {
            "alpha": alpha,
            "network": network,
            "status": tr.status,
            "effort_l2": effort,
            "shift": shift,
            "effort_per_shift2": per,
        }
    )


_CELLS: dict[str, Callable[..., dict]] = {
    "alpha0": alpha0_cell,
    "alpha10": alpha10_cell,
    "switching": switching_cell,
    "effort": effort_cell,
}
#: The version of a cell's cached result (a cell file of another version is recomputed).
FORMAT = 1


def cell_task(task: dict) -> dict:
    """The result of one cell ``task`` (a task of :func:`study_tasks`): the worker function of
    the sweep runner, a pure function of its task."""
    kw = {k: v for k, v in task.items() if k not in ("format", "study")}
    return _CELLS[task["study"]](**kw)


def _tasks_of(study: str, plant: str, duration: float, **cells) -> dict[str, dict]:
    head = {"format": FORMAT, "study": study, "plant": plant, "duration": float(duration)}
    return {f"{study}_{name}": {**head, **kw} for name, kw in cells.items()}


def study_tasks(study: str, plant: str = "pymunk", **settings) -> dict[str, dict]:
    """The cells of ``study`` (one of :data:`STUDIES`) with its keyword ``settings`` (those of its
    study function, its defaults for the rest): cell name -> task, in the study's order."""
    if study not in STUDIES:
        raise ValueError(f"study must be one of {STUDIES}, got {study!r}")
    if plant not in PLANTS:
        raise ValueError(f"plant must be one of {tuple(PLANTS)}, got {plant!r}")
    s = _study_settings(study, settings)
    cells: dict[str, dict]
    if study == "alpha0":
        cells = {f"{n}_{o}": dict(network=n, operator=o) for n in ALPHA0_NETWORKS for o in ALPHA0_OPERATORS}
    elif study == "alpha10":
        cells = {
            f"{h}_{kind}-{float(v)!r}": dict(
                history=h, kind=kind, value=float(v), periods=int(s["periods"]), runs=int(s["runs"])
            )
            for h in s["histories"]
            for kind, values in (("jitter", s["halves"]), ("loss", s["losses"]))
            for v in values
        }
    elif study == "switching":
        cells = {n: dict(network=n) for n in SWITCHING_NETWORKS}
    else:
        from ..network import PRESETS

        cells = {
            f"alpha-{float(a)!r}_{n}": dict(alpha=float(a), network=n, seed=int(s["seed"]))
            for a in s["alphas"]
            for n in PRESETS
        }
    return _tasks_of(study, plant, s["duration"], **cells)


def _study_settings(study: str, settings: dict) -> dict:
    """The study function's defaults under ``settings``; an unknown setting is a ValueError."""
    import inspect

    params = inspect.signature(_STUDY_FUNCTIONS[study]).parameters
    known = [k for k in params if k != "plant"]
    unknown = sorted(set(settings) - set(known))
    if unknown:
        raise ValueError(f"unknown setting(s) {unknown} of study {study!r}; its settings are {known}")
    return {k: settings.get(k, params[k].default) for k in known}


def assemble(study: str, plant: str, results: dict, **settings) -> dict:
    """The result of ``study`` from its cells' ``results`` (cell name -> :func:`cell_task`'s
    result, as computed or as read back from JSON): what the study function returns."""
    s = _study_settings(study, settings)
    rs = [results[name] for name in study_tasks(study, plant, **settings)]
    duration = float(s["duration"])
    if study == "alpha0":
        keys = [(n, o) for n in ALPHA0_NETWORKS for o in ALPHA0_OPERATORS]
        runs: dict = {}
        for (n, o), r in zip(keys, rs):
            arrays = {k: np.asarray(r[k], dtype=np.float64) for k in ("t", "spread", "mean", "final")}
            runs[(ALPHA0_NETWORKS[n][0], ALPHA0_OPERATORS[o][0])] = {**r, **arrays}
        lossy, const = ALPHA0_NETWORKS["lossy"][0], ALPHA0_NETWORKS["constant"][0]
        pd = ALPHA0_OPERATORS["pd"][0]
        diff = float(np.linalg.norm(runs[(lossy, pd)]["final"] - runs[(const, pd)]["final"]))
        return {"duration": duration, "plant": plant, "runs": runs, "operator_difference": diff}
    if study == "alpha10":
        return {"duration": duration, "plant": plant, "rows": [dict(r) for r in rs]}
    if study == "switching":
        named = {
            SWITCHING_NETWORKS[n][0]: {
                **r,
                "t": np.asarray(r["t"], np.float64),
                "spread": np.asarray(r["spread"], np.float64),
            }
            for n, r in zip(SWITCHING_NETWORKS, rs)
        }
        switching = SWITCHING_NETWORKS["sequence"][1]()
        assert isinstance(switching, SwitchingNetwork)  # the "switching" preset
        return {"duration": duration, "plant": plant, "runs": named, "joint_window": switching.joint_window}
    rows, base = [], None
    for r in rs:
        if r["network"] == "paper":
            base = r["effort_per_shift2"]
        rows.append({**r, "ratio": r["effort_per_shift2"] / base if base else None})
    return {"rows": rows, "duration": duration, "plant": plant}


def _direct(study: str, plant: str, settings: dict) -> dict:
    """``study`` computed here, cell after cell (the study functions)."""
    tasks = study_tasks(study, plant, **settings)
    return assemble(study, plant, {name: cell_task(t) for name, t in tasks.items()}, **settings)


def alpha0_study(plant: str = "pymunk", duration: float = 60.0) -> dict:
    """alpha = 0: constant 0.5 s delays against the ``"lossy"`` preset, free and with the PD
    operator on robot 1 from t = 10 s."""
    return _direct("alpha0", plant, dict(duration=duration))


def alpha10_study(
    plant: str = "pymunk",
    duration: float = 40.0,
    halves=(0.0, 0.1, 0.2, 0.3, 0.4, 0.5),
    losses=(0.0, 0.1, 0.2, 0.3, 0.5, 0.7),
    histories=("zero", "initial"),
    periods: int = 20000,
    runs: int = 200,
) -> dict:
    """alpha = 10, no input: rows of (history, kind, value, deviation from Theorem 1 with the
    constant 0.5 s delay, error of the mean-age heuristic, mean age in periods, final spread)."""
    s = dict(duration=duration, halves=halves, losses=losses, histories=histories, periods=periods, runs=runs)
    return _direct("alpha10", plant, s)


def switching_study(plant: str = "pymunk", duration: float = 120.0) -> dict:
    """alpha = 0 on the ``"switching"`` preset (1 s each in turn) and on random rounds (stays of
    0.5-1.5 s), with the paper's fixed graph for comparison."""
    return _direct("switching", plant, dict(duration=duration))


def effort_study(plant: str = "pymunk", duration: float = 40.0, alphas=(1.0, 0.05, 0.0), seed: int = 0) -> dict:
    """The paper's PD operator (robot 1 toward x_h = (2.6, 0.9) from t = 10 s) on every network
    preset of :data:`consensus_env.network.PRESETS`, for each alpha: the effort ``int ||F||^2
    dt`` (N^2 s), the consensus shift since engagement (m) and the effort per squared metre of
    shift (the price of moving the network), with its ratio to the paper's constant-delay network."""
    return _direct("effort", plant, dict(duration=duration, alphas=alphas, seed=seed))


_STUDY_FUNCTIONS = {
    "alpha0": alpha0_study,
    "alpha10": alpha10_study,
    "switching": switching_study,
    "effort": effort_study,
}


# --- figures -----------------------------------------------------------------------------------------
def _figure(path: Path, draw, size=(7.0, 4.0)) -> Path:
    fig = agg_figure(figsize=size, layout="constrained")
    draw(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=90)
    return path


def plot_alpha0(res: dict, path: Path) -> Path:
    def draw(fig):
        ax1, ax2 = fig.subplots(1, 2)
        for (label, op), r in res["runs"].items():
            style = "-" if label.startswith("constant") else "--"
            ax1.semilogy(r["t"], np.maximum(r["spread"], 1e-9), style, lw=1.2, label=f"{label}, {op}")
            if op == "PD operator":
                ax2.plot(r["t"], r["mean"][:, 0], style, lw=1.2, label=f"X, {label}")
                ax2.plot(r["t"], r["mean"][:, 1], style, lw=1.2, label=f"Y, {label}")
        ax1.axhline(1e-3, color="0.5", lw=0.8, ls=":")
        ax1.set_xlabel("t (s)")
        ax1.set_ylabel("spread of the arms (m)")
        ax1.set_title("alpha = 0: spread (1 mm dotted)", fontsize=9)
        ax1.legend(fontsize=6)
        ax2.set_xlabel("t (s)")
        ax2.set_ylabel("mean end-effector position (m)")
        ax2.set_title(
            f"PD operator from 10 s: final positions {res['operator_difference'] * 1000:.2f} mm apart", fontsize=9
        )
        ax2.legend(fontsize=6)
        for ax in (ax1, ax2):
            ax.grid(True, alpha=0.3)

    return _figure(path, draw, (8.0, 3.6))


def plot_alpha10(res: dict, path: Path) -> Path:
    rows = res["rows"]

    def draw(fig):
        axes = fig.subplots(1, 2)
        for ax, kind, xlabel in (
            (axes[0], "jitter", "jitter half-width h (s): delays in [0.5 - h, 0.5 + h]"),
            (axes[1], "loss", "Bernoulli loss rate p (constant 0.5 s delay)"),
        ):
            for history, colour in (("zero", "C0"), ("initial", "C1")):
                sel = [r for r in rows if r["kind"] == kind and r["history"] == history]
                if not sel:
                    continue
                v = [r["value"] for r in sel]
                ax.semilogy(
                    v,
                    [max(r["deviation"], 1e-6) * 1000 for r in sel],
                    "o-",
                    color=colour,
                    label=f"{history} history: vs Theorem 1 (T = 0.5 s)",
                )
                ax.semilogy(
                    v,
                    [max(r["heuristic_error"], 1e-6) * 1000 for r in sel],
                    "s--",
                    color=colour,
                    label=f"{history} history: vs mean-age Theorem 1",
                )
            ax.axhline(5.0, color="0.5", lw=0.8, ls=":")
            ax.set_xlabel(xlabel, fontsize=8)
            ax.set_ylabel("|final value - prediction| (mm)")
            ax.grid(True, alpha=0.3, which="both")
            ax.legend(fontsize=6)
        axes[0].set_title("alpha = 10, no input: jitter (5 mm dotted)", fontsize=9)
        axes[1].set_title("alpha = 10, no input: loss", fontsize=9)

    return _figure(path, draw, (8.0, 3.6))


def plot_switching(res: dict, path: Path) -> Path:
    def draw(fig):
        ax = fig.add_subplot()
        for label, r in res["runs"].items():
            ax.semilogy(r["t"], np.maximum(r["spread"], 1e-9), lw=1.2, label=label)
        ax.axhline(1e-3, color="0.5", lw=0.8, ls=":")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("spread of the arms (m)")
        ax.set_title("alpha = 0: three graphs without a spanning tree, union = the paper's graph", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)

    return _figure(path, draw, (6.0, 3.6))


# --- tables and CLI --------------------------------------------------------------------------------------
def table_alpha0(res: dict) -> str:
    lines = ["| network | operator | status | final spread (mm) | final mean (m) |", "|---|---|---|---|---|"]
    for (label, op), r in res["runs"].items():
        lines.append(
            f"| {label} | {op} | {r['status']} | {r['final_spread'] * 1000:.4f} | "
            f"({r['final'][0]:.4f}, {r['final'][1]:.4f}) |"
        )
    lines.append(f"\nwith the operator the two final means are {res['operator_difference'] * 1000:.2f} mm apart")
    return "\n".join(lines)


def table_alpha10(res: dict) -> str:
    lines = [
        "| history | model | value | status | mean age (periods) | vs Theorem 1, T = 0.5 s (mm) | "
        "vs mean-age Theorem 1 (mm) | spread (mm) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in res["rows"]:
        v = f"h = {r['value']:g} s" if r["kind"] == "jitter" else f"p = {r['value']:g}"
        lines.append(
            f"| {r['history']} | {r['kind']} | {v} | {r['status']} | {r['mean_age']:.1f} | "
            f"{r['deviation'] * 1000:.2f} | {r['heuristic_error'] * 1000:.2f} | {r['spread'] * 1000:.4f} |"
        )
    return "\n".join(lines)


def table_switching(res: dict) -> str:
    lines = ["| network | status | spread at the end (mm) | spread below 1 mm from (s) |", "|---|---|---|---|"]
    for label, r in res["runs"].items():
        tb = "never" if r["time_below_1mm"] is None else f"{r['time_below_1mm']:.1f}"
        lines.append(f"| {label} | {r['status']} | {r['final_spread'] * 1000:.4f} | {tb} |")
    lines.append(f"\njoint window of the sequence: {res['joint_window']:g} s")
    return "\n".join(lines)


def table_effort(res: dict) -> str:
    lines = [
        "| alpha | network | status | effort ∫‖F‖² dt (N² s) | shift (m) | effort / shift² (N² s/m²) | vs paper |",
        "|---:|---|---|---:|---:|---:|---:|",
    ]
    for r in res["rows"]:
        lines.append(
            f"| {r['alpha']:g} | {r['network']} | {r['status']} | {r['effort_l2']:.4g} | {r['shift']:.4f} | "
            f"{r['effort_per_shift2']:.4g} | {r['ratio']:.3f} |"
        )
    return "\n".join(lines)


def quick_settings(study: str, quick: bool = False) -> dict:
    """The settings ``consensus-env networks`` runs ``study`` with: the study function's
    defaults, or with ``quick`` short runs (a tenth of the duration; alpha10 on a coarse grid,
    zero history only; effort over 12 s)."""
    if study not in STUDIES:
        raise ValueError(f"study must be one of {STUDIES}, got {study!r}")
    if not quick:
        return {}
    if study == "alpha10":
        return dict(duration=4.0, halves=(0.0, 0.3), losses=(0.0, 0.3), histories=("zero",), periods=1000, runs=5)
    return {"alpha0": dict(duration=6.0), "switching": dict(duration=12.0), "effort": dict(duration=12.0)}[study]


_FIGURES = {"alpha0": plot_alpha0, "alpha10": plot_alpha10, "switching": plot_switching}
_TABLES = {"alpha0": table_alpha0, "alpha10": table_alpha10, "switching": table_switching, "effort": table_effort}


def run_studies(
    out,
    studies=STUDIES,
    *,
    plant: str = "pymunk",
    quick: bool = False,
    figures: bool = True,
    progress: bool = False,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
) -> dict:
    """The ``studies`` with :func:`quick_settings`, every cell (one simulation: :func:`study_tasks`)
    one task of :func:`consensus_env.backends.run_cached` on ``backend`` (``local``: ``workers``
    processes; ``ray``: Ray tasks at ``address``), cached in ``OUT/cells/<study>_<cell>.json``
    with the task it was made from: a second run into the same ``out`` reuses every cell whose
    task is unchanged (an interrupted run resumes) and recomputes the others (another plant,
    ``quick``).  Writes the figures into ``out`` (unless ``figures`` is false).  Returns
    ``{"results": study -> its study function's result, "text": study -> its printed section,
    "computed": [cell, ...], "reused": [cell, ...]}``."""
    studies = list(dict.fromkeys(studies))  # each once, in the order given
    plan = {name: quick_settings(name, quick) for name in studies}
    tasks: dict[str, dict] = {}
    for name in studies:
        tasks.update(study_tasks(name, plant, **plan[name]))
    backends.check_options(backend, workers, address)
    root = backends.prepare_output_dir(out, "out")
    cells_dir = backends.prepare_output_dir(root / "cells", "out")
    done, computed = backends.run_cached(
        cell_task,
        tasks,
        cells_dir,
        json_kwargs=dict(indent=1),
        progress=progress,
        desc="networks",
        unit="run",
        backend=backend,
        workers=workers,
        address=address,
    )
    results, text = {}, {}
    for name in studies:
        res = results[name] = assemble(name, plant, done, **plan[name])
        path = _FIGURES[name](res, root / f"networks_{name}.png") if figures and name in _FIGURES else None
        fig = "" if path is None else f"\n\nfigure: {path}"
        text[name] = f"## {name} ({plant} plant)\n\n{_TABLES[name](res)}{fig}\n"
    return {"results": results, "text": text, "computed": computed, "reused": [k for k in tasks if k not in computed]}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``consensus-env networks``: the fields of :class:`NetworksConfig`."""
    add_fields(parser, NetworksConfig)


def run(args: argparse.Namespace) -> int:
    """The studies of the record of ``args``; print their sections.  Exit 2 on a usage problem."""
    start = time.perf_counter()
    cfg = config_from_args(args)
    try:
        done = run_studies(**cfg.kwargs())
    except ValueError as exc:
        print(f"consensus-env networks: {exc}", file=sys.stderr)
        return 2
    for text in done["text"].values():
        print(text)
    print(
        f"{len(done['computed'])} run(s) computed, {len(done['reused'])} reused, {time.perf_counter() - start:.0f} s "
        f"(cells in {Path(cfg.out) / 'cells'})",
        file=sys.stderr,
    )
    return 0
