"""How slow a human can the network take?  The delay margin of each controller setting.

    consensus-env delay-margin [--alphas ...] [--KIs ...] [--episodes N] [--seed S]
        [--plant analytic|pymunk] [--duration T] [--window W] [--tol D] [--max-delay D]
        [--resolution R] [--lag TAU] [--confirm CELL,...] [--out DIR] [--no-figures]
        [--backend local|ray] [--workers N] [--address ADDR]

For each cell of the benchmark's sweep (dynamic alpha in
:data:`~baselines.experiments.benchmark.ALPHAS`, kinematic KI in
:data:`~baselines.experiments.benchmark.KIS` at alpha = 0) the operator is
:class:`~baselines.policies.human.DelayedPD` (the paper's PD human with a reaction delay ``d``
and the neuromuscular lag ``lag``) on random targets, one episode per seed
``seed, seed + 1, ...``.  At a delay ``d`` the closed loop **holds** when, on every seed,

* it **stays up**: the episode ends with status ``"ok"`` (no failure check of
  :mod:`consensus_env.margins` fired), and
* it **settles**: over the last ``window`` seconds the operator's force ``F(t)`` (N, as the env
  applies it, ``info["force"]``) stays within ``tol`` newtons of its final value,
  ``max_{t >= T - window} |F(t) - F(T)| <= tol`` (the delayed loop loses by oscillating: the
  force swings against its limit; a slowly drifting consensus moves the force by well under a
  newton over the window).

The **delay margin** is the largest delay at which the loop holds, found by :func:`bisect` on
``[0, max_delay]`` to ``resolution`` seconds: the result is the bracket ``(held, lost)`` of the
last delay that held and the first that did not.  The bisection presumes that holding is
monotone in the delay (it checks nothing between its probes); the *mechanism* of the loss is
read from the runs at ``lost``: per seed the status and the failure check that fired
(``info["failure"]``), or, when the loop stayed up but did not settle, the consensus
force excursion over the window; and in both cases the failure margin (``margin_<check>``) that came
closest to 0 over the episode.

Output in ``OUT``: ``delay_margin.json`` (the settings and every probe), ``delay_margin.md``
(the table) and ``delay_margin.png`` (the margin against alpha and KI).  ``--confirm`` names
cells (``dynamic_alpha-0.05``, ``kinematic_alpha-0_KI-10``) whose bracket is rerun on the pymunk
plant (same seeds): the table says whether pymunk agrees at both ends.  Each cell is one task of
:func:`consensus_env.backends.run_cached` (``--backend local|ray``), its result cached in
``OUT/cells/<label>.json`` with its settings, so a second run into ``OUT`` reuses the cells whose
settings did not change and an interrupted study resumes.

The command's options are the fields of :class:`DelayMarginConfig`, one each, in
:mod:`baselines.experiments.delay_margin_config` (with the study's :data:`DEFAULTS`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from consensus_env import backends
from consensus_env.cell import DYNAMIC, KINEMATIC, Cell, sweep_cells, takes_KI
from consensus_env.files import agg_figure, atomic_write, atomic_write_text
from consensus_env.margins import MARGINS
from consensus_env.options import add_fields
from consensus_env.scenarios import PLANTS

from ..arguments import check_env_option, check_int, check_number, jsonable
from ..policies.human import DelayedPD
from .benchmark import ALPHAS, KIS
from .delay_margin_config import DEFAULT_OUT, DEFAULTS, DelayMarginConfig, config_from_args

__all__ = [
    "bisect",
    "cells",
    "cell_label",
    "probe",
    "mechanism",
    "delay_margin",
    "study",
    "format_markdown",
    "add_arguments",
    "run",
    "DEFAULTS",
    "DEFAULT_OUT",
    "DelayMarginConfig",
    "config_from_args",
]

FORMAT = 1


# --- the bisection ----------------------------------------------------------------------------------
def bisect(holds, lo: float, hi: float, resolution: float) -> dict:
    """Bracket the largest ``x`` in ``[lo, hi]`` with ``holds(x)`` true, presuming ``holds`` is
    true below a threshold and false above it.  Returns ``{"held": a, "lost": b, "probes": [(x,
    result), ...]}`` with ``holds(a)`` true, ``holds(b)`` false and ``b - a <= resolution``;
    ``held`` is None when ``holds(lo)`` is false, ``lost`` None when ``holds(hi)`` is true."""
    lo = check_number("lo", lo)
    hi = check_number("hi", hi)
    resolution = check_number("resolution", resolution, positive=True)
    if not hi > lo:
        raise ValueError(f"hi must be > lo, got lo={lo!r}, hi={hi!r}")
    probes = []

    def ask(x):
        r = bool(holds(x))
        probes.append((x, r))
        return r

    if not ask(lo):
        return {"held": None, "lost": lo, "probes": probes}
    if ask(hi):
        return {"held": hi, "lost": None, "probes": probes}
    a, b = lo, hi
    while b - a > resolution:
        m = 0.5 * (a + b)
        if ask(m):
            a = m
        else:
            b = m
    return {"held": a, "lost": b, "probes": probes}


# --- the cells ------------------------------------------------------------------------------------
def cells(alphas=ALPHAS, KIs=KIS) -> list[Cell]:
    """The :class:`~consensus_env.cell.Cell` of the sweep (:func:`~consensus_env.cell.sweep_cells`):
    dynamic alphas, then kinematic KIs at alpha = 0."""
    for name, values in (("alphas", alphas), ("KIs", KIs)):
        if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
            raise ValueError(f"{name} must be a sequence of numbers >= 0, got {values!r}")
        for v in values:
            check_number(name, v, minimum=0.0)
    out = sweep_cells(alphas, KIs)
    if not out:
        raise ValueError("the grid is empty: give at least one alpha or one KI")
    return out


def cell_label(cell) -> str:
    """``dynamic_alpha-0.05`` or ``kinematic_alpha-0_KI-10`` (:attr:`~consensus_env.cell.Cell.stem`)."""
    return _check_cell(cell).stem


def _check_cell(cell) -> Cell:
    """A :class:`~consensus_env.cell.Cell`, or ``(controller, alpha, KI)`` of the two sweeps'
    controllers with KI given exactly for the kinematic one."""
    if isinstance(cell, Cell):
        return cell
    try:
        ok = isinstance(cell, (tuple, list)) and len(cell) == 3 and cell[0] in (DYNAMIC, KINEMATIC)
        ok = ok and takes_KI(cell[0]) == (cell[2] is not None)
        checked = Cell(*cell) if ok else None
    except ValueError:
        checked = None
    if checked is None:
        raise ValueError(
            f"cell must be ({DYNAMIC!r}, alpha, None) or ({KINEMATIC!r}, alpha, KI) with numbers >= 0, got {cell!r}"
        )
    return checked


def _check_seeds(seeds) -> list[int]:
    if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__iter__"):
        raise ValueError(f"seeds must be a non-empty sequence of ints >= 0, got {seeds!r}")
    seeds = list(seeds)
    if not seeds:
        raise ValueError(f"seeds must be a non-empty sequence of ints >= 0, got {seeds!r}")
    return [check_int("seeds", s, 0) for s in seeds]


def _settle(plant, duration, window, tol, lag) -> dict:
    if plant not in PLANTS:
        raise ValueError(f"plant must be one of {list(PLANTS)}, got {plant!r}")
    duration = check_env_option("duration", check_number("duration", duration, positive=True))
    window = check_number("window", window, positive=True)
    if window >= duration:
        raise ValueError(f"window must be shorter than duration={duration!r}, got {window!r}")
    return dict(
        plant=plant,
        duration=duration,
        window=window,
        tol=check_number("tol", tol, positive=True),
        lag=check_number("lag", lag, minimum=0.0),
    )


# --- one probe: a delay on every seed -----------------------------------------------------------------
def _episode(cell, delay: float, seed: int, s: dict) -> dict:
    import gymnasium

    from consensus_env.envs import GYM_ID

    kw = dict(cell.options(), target="random", plant=s["plant"], duration=s["duration"])
    env = gymnasium.make(GYM_ID, **kw).unwrapped
    try:
        policy = DelayedPD.for_env(env, delay=delay, lag=s["lag"])
        policy.reset([seed])
        obs, info = env.reset(seed=seed)
        t, c, f = [0.0], [np.asarray(info["consensus"], dtype=np.float64).copy()], [np.zeros(2)]
        low = dict.fromkeys(MARGINS, 1.0)
        while True:
            obs, _, term, trunc, info = env.step(policy(obs[None])[0])
            t.append(float(info["time"]))
            c.append(np.asarray(info["consensus"], dtype=np.float64).copy())
            f.append(np.asarray(info["force"], dtype=np.float64).copy())
            for m in MARGINS:
                low[m] = min(low[m], float(info[f"margin_{m}"]))
            if term or trunc:
                break
    finally:
        env.close()
    t, c, f = np.asarray(t), np.asarray(c), np.asarray(f)
    status = str(info["status"])
    tail = t >= t[-1] - s["window"]
    finite = np.isfinite(f).all()
    excursion = float(np.max(np.linalg.norm(f[tail] - f[-1], axis=1))) if finite else float("inf")
    up = status == "ok"
    settled = up and t[-1] >= s["duration"] - 1e-9 and excursion <= s["tol"]
    closest = min(low, key=low.get)
    return {
        "seed": int(seed),
        "status": status,
        "failure": str(info["failure"]) or None,
        "time": float(t[-1]),
        "up": up,
        "settled": bool(settled),
        "excursion": excursion,
        "min_margins": low,
        "closest": closest,
    }


def probe(cell, delay: float, seeds, **settings) -> dict:
    """Run ``DelayedPD`` with ``delay`` (s) on ``cell`` once per seed; ``holds`` when every episode
    stays up and settles (see the module doc).  ``settings``: ``plant``, ``duration``,
    ``window``, ``tol``, ``lag`` (defaults :data:`DEFAULTS`)."""
    cell = _check_cell(cell)
    delay = check_number("delay", delay, minimum=0.0)
    seeds = _check_seeds(seeds)
    s = _settings(settings)
    runs = [_episode(cell, delay, seed, s) for seed in seeds]
    return {"delay": delay, "holds": all(r["settled"] for r in runs), "runs": runs}


def _settings(settings: dict) -> dict:
    known = ("plant", "duration", "window", "tol", "lag")
    unknown = sorted(set(settings) - set(known))
    if unknown:
        raise ValueError(f"unknown setting(s) {unknown}; the settings are {list(known)}")
    return _settle(**{k: settings.get(k, DEFAULTS[k]) for k in known})


def mechanism(p: dict) -> str:
    """What went wrong in the runs of probe ``p`` (a lost delay), in words."""
    parts = []
    for r in p["runs"]:
        if r["settled"]:
            continue
        if not r["up"]:
            what = f"{r['status']} ({r['failure']}) at t = {r['time']:.2f} s"
        else:
            what = f"up, unsettled (force excursion {r['excursion']:.3g} N)"
        parts.append(f"seed {r['seed']}: {what}; lowest margin {r['closest']} {r['min_margins'][r['closest']]:.2f}")
    return "; ".join(parts)


def delay_margin(cell, seeds, *, max_delay=DEFAULTS["max_delay"], resolution=DEFAULTS["resolution"], **settings):
    """The delay margin of ``cell`` (a :class:`~consensus_env.cell.Cell` or ``(controller, alpha, KI)``) over ``seeds``: :func:`bisect` of
    :func:`probe` on ``[0, max_delay]`` to ``resolution`` s.  Returns the bracket (``held``,
    ``lost``), every probe, and the mechanism of the loss at ``lost``."""
    cell = _check_cell(cell)
    seeds = _check_seeds(seeds)
    max_delay = check_number("max_delay", max_delay, positive=True)
    resolution = check_number("resolution", resolution, positive=True)
    s = _settings(settings)
    probes = {}

    def holds(d):
        probes[d] = probe(cell, d, seeds, **s)
        return probes[d]["holds"]

    b = bisect(holds, 0.0, max_delay, resolution)
    lost = None if b["lost"] is None else probes[b["lost"]]
    return {
        "cell": list(cell),
        "label": cell_label(cell),
        "seeds": seeds,
        "held": b["held"],
        "lost": b["lost"],
        "mechanism": None if lost is None else mechanism(lost),
        "lost_runs": None if lost is None else lost["runs"],
        "probes": [probes[d] for d, _ in b["probes"]],
    }


# --- the study ------------------------------------------------------------------------------------
def _cell_task(task: dict) -> dict:
    """One cell of the study, as :func:`study` sends it to a worker: its :func:`delay_margin`
    and, with ``confirm``, both ends of its bracket rerun on pymunk."""
    cell = Cell(*task["cell"])
    s, seeds = dict(task["settings"]), list(task["seeds"])
    t0 = time.perf_counter()
    r = delay_margin(cell, seeds, max_delay=task["max_delay"], resolution=task["resolution"], **s)
    if task["confirm"]:
        pm = {**s, "plant": "pymunk"}
        ends = [d for d in (r["held"], r["lost"]) if d is not None]
        r["pymunk"] = {f"{d:.6g}": probe(cell, d, seeds, **pm)["holds"] for d in ends}
        r["pymunk_agrees"] = all(r["pymunk"][f"{d:.6g}"] == (d == r["held"]) for d in ends)
    r["wall_time"] = time.perf_counter() - t0
    return jsonable(r)


def study(
    out,
    *,
    alphas=ALPHAS,
    KIs=KIS,
    episodes=DEFAULTS["episodes"],
    seed=DEFAULTS["seed"],
    max_delay=DEFAULTS["max_delay"],
    resolution=DEFAULTS["resolution"],
    confirm=(),
    figures: bool = True,
    progress: bool = True,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    **settings,
) -> dict:
    """Every cell's :func:`delay_margin` over seeds ``seed .. seed + episodes - 1``; ``confirm``:
    cell labels whose bracket is rerun on pymunk.  Writes ``OUT/delay_margin.{json,md,png}``.

    Each cell is one task of :func:`consensus_env.backends.run_cached` on ``backend``
    (``local``: ``workers`` processes, default one per core up to the cap; ``ray``: Ray tasks at
    ``address``), cached in ``OUT/cells/<label>.json`` with the settings it was made from: a
    second run into the same ``OUT`` reuses every cell whose settings are unchanged (an
    interrupted study resumes), and recomputes the others."""
    grid = cells(alphas, KIs)
    episodes = check_int("episodes", episodes, 1)
    seed = check_int("seed", seed, 0)
    s = _settings(settings)
    labels = [cell_label(c) for c in grid]
    confirm = list(confirm)
    bad = [c for c in confirm if c not in labels]
    if bad:
        raise ValueError(f"confirm names cells not in the grid: {bad}; the cells are {labels}")
    seeds = list(range(seed, seed + episodes))
    max_delay = check_number("max_delay", max_delay, positive=True)
    resolution = check_number("resolution", resolution, positive=True)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    tasks = {
        label: jsonable(
            {
                "format": FORMAT,
                "cell": list(c),
                "seeds": seeds,
                "settings": s,
                "max_delay": max_delay,
                "resolution": resolution,
                "confirm": label in confirm,
            }
        )
        for label, c in zip(labels, grid)
    }

    def done(label, r):
        if progress:
            print(f"{label}: held {r['held']}, lost {r['lost']} ({r['wall_time']:.1f} s)", file=sys.stderr)

    results, computed = backends.run_cached(
        _cell_task,
        tasks,
        out / "cells",
        on_done=done,
        json_kwargs=dict(indent=1),
        progress=False,
        backend=backend,
        workers=workers,
        address=address,
    )
    payload = {
        "format": FORMAT,
        "settings": {**s, "seeds": seeds, "max_delay": max_delay, "resolution": resolution, "operator": "delayed_pd"},
        "rows": list(results.values()),
        "cells": {"computed": computed, "reused": [k for k in tasks if k not in computed]},
        "wall_time": time.perf_counter() - start,
    }
    atomic_write_text(out / "delay_margin.json", json.dumps(jsonable(payload), indent=1) + "\n")
    atomic_write_text(out / "delay_margin.md", format_markdown(payload) + "\n")
    if figures:
        _figure(out / "delay_margin.png", payload)
    return payload


def _d(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def format_markdown(payload: dict) -> str:
    s = payload["settings"]
    lines = [
        f"Delay margin of `delayed_pd` (lag {s['lag']:g} s), {s['plant']} plant, seeds {s['seeds']}, "
        f"{s['duration']:g} s episodes, settled: the operator's force within {s['tol']:g} N of its final value over the "
        f"last {s['window']:g} s; bisection on [0, {s['max_delay']:g}] s to {s['resolution']:g} s.",
        "",
        "| cell | held (s) | lost (s) | pymunk at held / lost | mechanism at lost |",
        "|---|---:|---:|---|---|",
    ]
    for r in payload["rows"]:
        pm = "-"
        if "pymunk" in r:
            pm = " / ".join("holds" if v else "lost" for v in r["pymunk"].values())
        lines.append(f"| {r['label']} | {_d(r['held'])} | {_d(r['lost'])} | {pm} | {r['mechanism'] or '-'} |")
    return "\n".join(lines)


def _figure(path: Path, payload: dict) -> None:
    fig = agg_figure(figsize=(7.0, 3.2))
    ax1, ax2 = fig.subplots(1, 2, sharey=True, gridspec_kw={"width_ratios": [2, 1]})
    dyn = [r for r in payload["rows"] if r["cell"][0] == DYNAMIC]
    kin = [r for r in payload["rows"] if r["cell"][0] == KINEMATIC]
    for ax, rows, key, name in ((ax1, dyn, 1, "alpha"), (ax2, kin, 2, "KI")):
        xs = [f"{r['cell'][key]:g}" for r in rows]
        held = [np.nan if r["held"] is None else r["held"] for r in rows]
        lost = [np.nan if r["lost"] is None else r["lost"] for r in rows]
        ax.plot(xs, held, "o-", color="tab:blue", label="held")
        ax.plot(xs, lost, "x--", color="tab:red", label="lost")
        ax.set_xlabel(name + (" (dynamic)" if key == 1 else " (kinematic, alpha = 0)"))
        ax.grid(alpha=0.3)
    ax1.set_ylabel("reaction delay (s)")
    ax1.legend(fontsize=8)
    s = payload["settings"]
    fig.suptitle(f"delay margin of delayed_pd (lag {s['lag']:g} s, {len(s['seeds'])} seeds)", fontsize=10)
    fig.set_layout_engine("constrained")
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=90))


# --- the command ------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``consensus-env delay-margin``: the fields of :class:`DelayMarginConfig`."""
    add_fields(parser, DelayMarginConfig)


def run(args: argparse.Namespace) -> int:
    """The study of the record of ``args``; print its table.  Exit 2 on a usage problem."""
    cfg = config_from_args(args)
    try:
        payload = study(**cfg.kwargs())
    except ValueError as exc:
        print(f"consensus-env delay-margin: {exc}", file=sys.stderr)
        return 2
    print(format_markdown(payload))
    return 0
