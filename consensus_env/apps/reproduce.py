"""Reproduce the paper's Sec. V: run every preset, write Figs. 2-9 and a table of final values.

    consensus-env reproduce [--out DIR] [--quick] [--preset NAME ...] [--plant pymunk|analytic]
        [--config paper|robust|FILE] [--set NAME=VALUE ...] [--workers N] [--no-figures]

or from Python::

    from consensus_env.apps.reproduce import reproduce
    rows = reproduce("reproduce_out")

Every entry of :data:`consensus_env.scenarios.PRESETS` is simulated for its ``duration`` with
seed 0 (the operator runs under the paper's :class:`~consensus_env.simulation.PDOperator`:
robot 1, ``x_h = (2.6, 0.9)``, kd 15, kp 30, from t = 10 s).  Runs go to a process pool of
:mod:`consensus_env.backends` (each run rebuilds its scenario from the preset name in its worker,
so results do not depend on the number of workers); ``plant`` replaces the presets' plant (the
pymunk reference by default); ``config`` applies a configuration's Scenario field changes to
every preset (:func:`consensus_env.scenarios.configuration`: ``"robust"`` measures how far the
robust options move the Sec. V values).  Output, every file written atomically (temporary file + ``os.replace``):

``OUT/figures/<slug>_x.png``, ``<slug>_y.png``
    end-effector X (and Y) of all six arms against time, as the paper's Figs. 2-9.
``OUT/reproduce.csv``, ``OUT/reproduce.json``, ``OUT/reproduce.md``
    one row per run (see :data:`COLUMNS`); the JSON adds units, the settings and a note.

The paper's Fig. 1 (the graph) and the initial configurations are not in its text: the default
graph and ``q0`` are a documented reconstruction (:data:`consensus_env.network.PAPER_EDGES`,
:data:`consensus_env.scenarios.PAPER_Q0`), and every output says so.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import re
import sys
import time
from pathlib import Path

import numpy as np

from .. import backends
from ..cell import scenario_KI
from ..files import agg_figure, atomic_write, atomic_write_text, require_matplotlib
from ..options import CONFIG, NO_FIGURES, NO_PROGRESS, OUT, PLANT, QUICK, SET, WORKERS, listing
from ..scenarios import PLANTS, PRESETS, configuration, preset
from ..simulation import PDOperator, simulate

__all__ = [
    "reproduce",
    "format_markdown",
    "add_arguments",
    "run",
    "COLUMNS",
    "NOTE",
    "SEED",
    "RECORD_EVERY",
    "QUICK_SCALE",
    "DEFAULT_OUT",
    "MAX_WORKERS",
    "slug",
]

#: Seed of every run (only the noisy V-D run draws random numbers).
SEED = 0
#: Control periods between recorded samples (4 x 5 ms = 20 ms).
RECORD_EVERY = 4
#: ``--quick`` multiplies every preset's duration by this.
QUICK_SCALE = 0.25
#: Default output directory of the command.
DEFAULT_OUT = "reproduce_out"
#: Default (and suggested maximum) number of worker processes.
MAX_WORKERS = backends.MAX_WORKERS

NOTE = (
    "The interaction graph (the paper's Fig. 1) and the initial joint angles q0 are not in the "
    "paper's text: these runs use a documented reconstruction (consensus_env.network.PAPER_EDGES, "
    "consensus_env.scenarios.PAPER_Q0), so agreement with the paper's values tests that "
    "reconstruction as much as the controller."
)

#: Row fields, in table order, with units (None: no unit).
COLUMNS: dict[str, str | None] = {
    "name": None,  # preset name (key of PRESETS)
    "controller": None,  # "dynamic" or "kinematic"
    "plant": None,  # "pymunk" (the reference) or "analytic"
    "alpha": None,  # integral gain of eq. (6)
    "KI": None,  # PI-servo integral gain (kinematic mode only; None for dynamic)
    "operator": None,  # True if the paper's PD operator acts on robot 1
    "duration": "s",  # simulated duration asked for
    "t_end": "s",  # time of the last sample (< duration if the run ended early)
    "final_x": "m",  # mean over the arms of X at the last sample
    "final_y": "m",
    "paper_x": "m",  # the paper's reported final value (None where it reports none)
    "paper_y": "m",
    "diff_x": "m",  # final - paper
    "diff_y": "m",
    "theorem1_x": "m",  # Theorem 1's prediction (alpha > 0, no operator), else None
    "theorem1_y": "m",
    "status": None,  # "ok", "diverged" or "singular"
    "max_gap": "m",  # largest pivot gap of the run (pymunk joints are soft)
}


# --- argument checks -----------------------------------------------------------------------------
def _check_presets(presets) -> list[str]:
    if presets is None:
        return list(PRESETS)
    if isinstance(presets, str):
        raise ValueError(
            f"presets must be a sequence of preset names, not the string {presets!r} (write [{presets!r}])"
        )
    try:
        names = list(presets)
    except TypeError:
        raise ValueError(f"presets must be None or a sequence of preset names, got {presets!r}") from None
    if not names:
        raise ValueError("presets must name at least one preset, got an empty sequence")
    for name in names:
        if not isinstance(name, str) or name not in PRESETS:
            raise ValueError(f"presets contains unknown preset {name!r}; choose from {list(PRESETS)}")
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"presets names {dupes} more than once")
    slugs = [slug(n) for n in names]
    clash = sorted(n for n, s in zip(names, slugs) if slugs.count(s) > 1)
    if clash:
        raise ValueError(f"presets {clash} would write the same figure files (slug {slug(clash[0])!r})")
    return names


def _check_scale(duration_scale) -> float:
    if (
        not isinstance(duration_scale, (int, float, np.integer, np.floating))
        or isinstance(duration_scale, bool)
        or not math.isfinite(duration_scale)
        or duration_scale <= 0
    ):
        raise ValueError(f"duration_scale must be a finite number > 0, got {duration_scale!r}")
    return float(duration_scale)


def _check_workers(workers, n_runs: int) -> int:
    backends.check_workers(workers)
    return backends.default_workers(n_runs) if workers is None else int(min(workers, n_runs))


def _check_plant(plant) -> str | None:
    if plant is not None and plant not in PLANTS:
        raise ValueError(f"plant must be None (the presets' own) or one of {PLANTS}, got {plant!r}")
    return plant


def _scenario(name: str, plant: str | None, fields: dict | None = None):
    changes = dict(fields or {})
    if plant is not None:
        changes["plant"] = plant
    return preset(name).replace(**changes) if changes else preset(name)


# --- one run (executed in a worker process) ----------------------------------------------------------
def _run_preset(task: tuple) -> dict:
    """Simulate the preset of ``task = (name, duration, plant)``; return the arrays the figures
    and the table need (picklable)."""
    name, duration, plant, fields = task
    spec = PRESETS[name]
    scenario = _scenario(name, plant, fields)
    operator = PDOperator() if spec["operator"] else None
    start = time.perf_counter()
    traj = simulate(scenario, duration, operator, seed=SEED, record_every=RECORD_EVERY)
    return dict(
        name=name,
        t=traj.t,
        x=traj.x,
        xo0=traj.xo0,
        status=traj.status,
        max_gap=float(traj.max_gap),
        wall_time=time.perf_counter() - start,
    )


def _simulate_all(
    names: list[str], scale: float, workers: int, progress: bool, plant: str | None = None, fields: dict | None = None
) -> dict[str, dict]:
    from tqdm.auto import tqdm

    # longest runs first, so that two workers finish together
    tasks = sorted(((name, PRESETS[name]["duration"] * scale, plant, fields) for name in names), key=lambda t: -t[1])
    results: dict[str, dict] = {}
    with tqdm(total=len(names), desc="reproduce", unit="run", disable=not progress) as bar:

        def on_done(task, result):
            results[task[0]] = result
            bar.set_postfix_str(task[0])
            bar.update()

        backends.run_tasks(_run_preset, tasks, on_done, backend="local", workers=workers)
    return results


# --- the table ----------------------------------------------------------------------------------------
def _num(v):
    """A finite Python float, or None."""
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _gain_value(g):
    """A scalar gain, or the list of a non-uniform diagonal."""
    vals = [float(v) for v in np.atleast_1d(g)]
    return vals[0] if all(v == vals[0] for v in vals) else vals


def _row(name: str, res: dict, duration: float, plant: str | None = None) -> dict:
    spec = PRESETS[name]
    scenario = _scenario(name, plant)
    final = res["x"][-1].mean(axis=0)
    paper = (spec.get("paper_x"), spec.get("paper_y"))
    theorem1 = (None, None)
    if not spec["operator"] and scenario.alpha > 0:
        theorem1 = tuple(scenario.network.predicted_consensus(res["xo0"]))
    fx, fy = _num(final[0]), _num(final[1])
    diff = [None if (f is None or p is None) else f - p for f, p in zip((fx, fy), paper)]
    return dict(
        name=name,
        controller=scenario.controller,
        plant=scenario.plant,
        alpha=scenario.alpha,
        KI=None if scenario_KI(scenario) is None else _gain_value(scenario.KI),
        operator=bool(spec["operator"]),
        duration=float(duration),
        t_end=_num(res["t"][-1]),
        final_x=fx,
        final_y=fy,
        paper_x=_num(paper[0]),
        paper_y=_num(paper[1]),
        diff_x=_num(diff[0]),
        diff_y=_num(diff[1]),
        theorem1_x=_num(theorem1[0]),
        theorem1_y=_num(theorem1[1]),
        status=res["status"],
        max_gap=_num(res["max_gap"]),
    )


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}f}" if digits else f"{v:g}"
    if isinstance(v, list):
        return "diag(" + ", ".join(f"{x:g}" for x in v) + ")"
    return str(v)


def format_markdown(rows: list[dict], duration_scale: float = 1.0) -> str:
    """The rows as a Markdown table, followed by the reconstruction note."""
    head = [
        "run",
        "controller",
        "alpha",
        "KI",
        "operator",
        "final X (m)",
        "final Y (m)",
        "paper X (m)",
        "paper Y (m)",
        "X - paper (m)",
        "Y - paper (m)",
        "Thm 1 X (m)",
        "Thm 1 Y (m)",
        "status",
        "max gap (mm)",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        cells = [
            r["name"],
            r["controller"],
            _fmt(r["alpha"], 0),
            _fmt(r["KI"], 0),
            _fmt(r["operator"]),
            _fmt(r["final_x"]),
            _fmt(r["final_y"]),
            _fmt(r["paper_x"]),
            _fmt(r["paper_y"]),
            _fmt(r["diff_x"]),
            _fmt(r["diff_y"]),
            _fmt(r["theorem1_x"]),
            _fmt(r["theorem1_y"]),
            r["status"] if r["t_end"] is None or r["status"] == "ok" else f"{r['status']} at t={r['t_end']:g} s",
            _fmt(None if r["max_gap"] is None else 1e3 * r["max_gap"], 3),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    notes = [
        "",
        f"Note: {NOTE}",
        "",
        "Final values are the mean over the six arms of the last sample; 'paper' is the value stated in "
        "Sec. V (V-C KI=0: 'approximately 2.59'; V-D: none stated); Thm 1 is Theorem 1's prediction "
        "for alpha > 0 without an operator; KI is the embedded PI servo's integral gain (kinematic mode "
        f"only). Seed {SEED}; operator: the paper's PD human on robot 1 from t = 10 s, x_h = (2.6, 0.9).",
    ]
    if duration_scale != 1.0:
        notes += [
            "",
            f"Durations scaled by {duration_scale:g}: the runs have not reached the paper's final "
            "values, so the differences are not a comparison with the paper.",
        ]
    return "\n".join(lines + notes) + "\n"


# --- atomic output ------------------------------------------------------------------------------------
_atomic_write = atomic_write
_atomic_write_text = atomic_write_text


def _csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(list(COLUMNS))
    for r in rows:
        w.writerow(
            ["" if r[k] is None else (";".join(map(str, r[k])) if isinstance(r[k], list) else r[k]) for k in COLUMNS]
        )
    return buf.getvalue()


# --- figures ------------------------------------------------------------------------------------------
def slug(name: str) -> str:
    """A file-name stem for a preset name: ``"V-B alpha=0.05"`` -> ``"v-b_alpha-0.05"``."""
    s = name.lower().replace("=", "-")
    s = re.sub(r"\s+", "_", s)
    return re.sub(r"[^a-z0-9._-]", "", s)


def _title(name: str, axis: str) -> str:
    spec = PRESETS[name]
    sc = preset(name)
    parts = [f"{sc.controller} controller", f"alpha = {sc.alpha:g}"]
    if scenario_KI(sc) is not None:
        parts.append(f"KI = {_fmt(_gain_value(sc.KI), 0)}")
    if sc.noise is not None:
        parts.append("measurement noise")
    parts.append("PD operator on robot 1" if spec["operator"] else "no operator")
    fig = spec.get("figures", (None, None))[0 if axis == "X" else 1]
    ref = f" (cf. paper {fig})" if fig else ""
    return f"Sec. {name}: {axis} of the end-effectors{ref}\n" + ", ".join(parts)


def _plot(path: Path, name: str, t: np.ndarray, values: np.ndarray, axis: str, refs: list) -> None:
    """One PNG: ``values`` (T, n) against ``t`` with reference lines ``(value, label, colour, style)``."""
    fig = agg_figure(figsize=(7.0, 4.2), layout="constrained")
    ax = fig.add_subplot()
    for i in range(values.shape[1]):
        ax.plot(t, values[:, i], lw=1.3, label=f"robot {i + 1}")
    for value, label, colour, style in refs:
        ax.axhline(value, ls=style, lw=1.0, color=colour, label=label)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel(f"end-effector {axis} in its base frame (m)")
    ax.set_title(_title(name, axis), fontsize=10)
    ax.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncols=2, loc="best")
    fig.text(
        0.995,
        0.005,
        "graph (Fig. 1) and q0: a reconstruction, not in the paper's text",
        ha="right",
        va="bottom",
        fontsize=6,
        color="0.4",
    )
    _atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=120))


def _figures(fig_dir: Path, row: dict, res: dict) -> list[Path]:
    name = row["name"]
    op = PDOperator() if row["operator"] else None
    paths = []
    for k, axis in enumerate("XY"):
        refs = []
        paper = row["paper_x" if k == 0 else "paper_y"]
        if paper is not None:
            refs.append((paper, f"paper: {paper:g} m", "black", "--"))
        if op is not None:
            refs.append((op.target[k], f"x_h: {op.target[k]:g} m", "tab:red", "--"))
        th = row["theorem1_x" if k == 0 else "theorem1_y"]
        if th is not None:
            refs.append((th, f"Theorem 1: {th:.4f} m", "0.45", ":"))
        path = fig_dir / f"{slug(name)}_{axis.lower()}.png"
        _plot(path, name, res["t"], res["x"][:, :, k], axis, refs)
        paths.append(path)
    return paths


def _operator_settings() -> dict:
    op = PDOperator()
    return dict(
        robot=op.robot + 1,
        robot_numbering="1-based, as in the paper",
        target=list(op.target),
        kd=op.kd,
        kp=op.kp,
        start=op.start,
    )


# --- the whole reproduction ---------------------------------------------------------------------------
def reproduce(
    out_dir,
    *,
    presets=None,
    duration_scale: float = 1.0,
    progress: bool = True,
    workers: int | None = None,
    figures: bool = True,
    plant: str | None = None,
    config="paper",
) -> list[dict]:
    """Run the Sec. V presets, write figures and the table into ``out_dir``, return the rows.

    ``presets``: preset names (default: all of :data:`PRESETS`, in order); ``duration_scale``
    multiplies every preset's duration (``< 1`` for smoke tests); ``progress`` shows a tqdm bar;
    ``workers``: worker processes (default ``min(2, cpu count, runs)``; 1 runs in this process);
    ``figures``: write the PNGs (needs matplotlib, the ``plot`` extra); ``plant``: None (each
    preset's own, the pymunk reference) or one of :data:`consensus_env.scenarios.PLANTS`;
    ``config``: ``"paper"`` (the presets as they are), ``"robust"``, a mapping of Scenario field
    changes or a JSON file of them, applied to every preset.

    Returns one dict per run with the keys of :data:`COLUMNS` (SI units), in the order of
    ``presets``.  Raises ValueError for an unknown preset, a non-positive ``duration_scale``, an
    unknown plant or an ``out_dir`` that is an existing file, before anything runs or is written.
    The temporaries a killed run left in ``out_dir`` are removed.
    """
    names = _check_presets(presets)
    scale = _check_scale(duration_scale)
    n_workers = _check_workers(workers, len(names))
    plant = _check_plant(plant)
    fields = configuration(config)
    for name in names:  # every field validated before anything runs
        _scenario(name, plant, fields)
    backends.check_output_dir(out_dir, "out_dir")
    if figures:
        require_matplotlib()
    out = backends.prepare_output_dir(out_dir, "out_dir")
    fig_dir = out / "figures"
    if figures:
        backends.prepare_output_dir(fig_dir, "out_dir")

    start = time.perf_counter()
    results = _simulate_all(names, scale, n_workers, progress, plant, fields)
    sim_time = time.perf_counter() - start
    rows = [_row(name, results[name], PRESETS[name]["duration"] * scale, plant) for name in names]

    fig_paths: dict[str, list[str]] = {}
    if figures:
        for row in rows:
            fig_paths[row["name"]] = [
                p.relative_to(out).as_posix() for p in _figures(fig_dir, row, results[row["name"]])
            ]

    payload = dict(
        note=NOTE,
        seed=SEED,
        record_every=RECORD_EVERY,
        duration_scale=scale,
        workers=n_workers,
        plant=plant,
        config={k: list(v) if isinstance(v, tuple) else v for k, v in fields.items()},
        operator=_operator_settings(),
        units={k: u for k, u in COLUMNS.items() if u},
        rows=rows,
        figures=fig_paths,
        wall_time={"simulation_total": sim_time, **{n: results[n]["wall_time"] for n in names}},
    )
    _atomic_write_text(out / "reproduce.json", json.dumps(payload, indent=2, allow_nan=False) + "\n")
    _atomic_write_text(out / "reproduce.csv", _csv_text(rows))
    _atomic_write_text(out / "reproduce.md", format_markdown(rows, scale))
    return rows


# --- command line -------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``consensus-env reproduce``."""
    OUT.add(parser, default=DEFAULT_OUT)
    QUICK.add(parser, help=f"scale every duration by {QUICK_SCALE:g} (a smoke test, not the paper's values)")
    listing(
        parser.add_argument(
            "--preset",
            action="append",
            metavar="NAME",
            choices=PRESETS,  # the registry itself: a preset registered later is a choice
            help="run only this preset (repeatable); one of: %(presets)s",
        ),
        presets=lambda: [repr(p) for p in PRESETS],
    )
    PLANT.add(parser, help="the arms' plant for every run (default: the presets' own, pymunk)")
    CONFIG.add(
        parser,
        help="a named configuration (%(configs)s; default %(default)s) or a JSON file of Scenario fields for every "
        "preset",
    )
    SET.add(parser)
    WORKERS.add(parser)
    NO_FIGURES.add(parser)
    NO_PROGRESS.add(parser)


def run(args: argparse.Namespace) -> int:
    """Run the reproduction; print the table. Exit status 1 if a run did not end "ok", 2 on a
    usage problem (one line on stderr) or a missing dependency."""
    scale = QUICK_SCALE if args.quick else 1.0
    start = time.perf_counter()
    try:
        config = {**configuration(args.config), **args.set} if args.set else args.config
        rows = reproduce(
            args.out,
            presets=args.preset,
            duration_scale=scale,
            progress=not args.no_progress,
            workers=args.workers,
            figures=not args.no_figures,
            plant=args.plant,
            config=config,
        )
    except (ImportError, ValueError) as exc:
        print(f"consensus-env reproduce: {exc}", file=sys.stderr)
        return 2
    print(format_markdown(rows, scale))
    print(
        f"Wrote {Path(args.out) / 'reproduce.csv'}, reproduce.json, reproduce.md"
        + ("" if args.no_figures else " and figures/*.png")
        + f" in {time.perf_counter() - start:.1f} s."
    )
    bad = [r["name"] for r in rows if r["status"] != "ok"]
    if bad:
        print(f"consensus-env reproduce: runs that did not end 'ok': {bad}", file=sys.stderr)
        return 1
    return 0
