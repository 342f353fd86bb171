"""The manipulability benchmark: operator effort, equilibrium shift and gain against alpha and KI.

    consensus-env benchmark [--quick] [--out DIR] [--backend local|ray] [--address ADDR]
        [--episodes N] [--seed S] [--duration T] [--target paper|random|X,Y] [--plant pymunk|analytic]
        [--operators zero,pd,cmaes,ppo,sac,...] [--joint-pd KD,KD,...] [--certificates] [--workers N]
        [--no-figures] [--no-progress]

or from Python::

    from baselines.experiments.benchmark import benchmark
    payload = benchmark("benchmark_out")          # the default sweep
    payload["rows"], payload["summary"]

The sweep (the *grid*) is every setting of

* the dynamic controller (eq. 12-14) with alpha in :data:`ALPHAS` = {10, 1, 0.1, 0.05, 0.01, 0}, and
* the kinematic controller over the PI velocity servo (Sec. IV) with alpha = 0 and the servo's
  integral gain KI in :data:`KIS` = {10, 1, 0},

crossed with the operators zero, pd, proportional (:mod:`baselines.policies.scripted`) and,
for every setting (dynamic or kinematic) where :func:`baselines.policies.trained.trained_policy`
can load a shipped model of that setting (``trained_policy(alpha, controller, KI=KI)``: a JSON
linear operator, or an SB3 zip with stable-baselines3 installed), trained; the notes name the
settings skipped.  ``operators`` may also name one algorithm's trained operators, ``cmaes``,
``ppo`` and ``sac`` (``--operators zero,pd,cmaes,ppo,sac``): each gets cells only where that
algorithm's model ships and loads (``trained_policy(..., algo=name)``), with a note of its own.
A trained cell's settings name its model file and SHA-256.  Each (setting, operator) pair is a
*cell*: :func:`run_cell` evaluates it with :func:`baselines.experiments.evaluate.evaluate` over
``episodes`` episodes with seeds ``seed``, ``seed + 1``, ... on the single-operator Gymnasium env
(default: the paper's target x_h = (2.6, 0.9), the pymunk plant and 30 s episodes after the env's
10 s warm-up).  A cell is a pure function of its settings, so
results do not depend on the backend, the number of workers or the order in which cells finish.
A *deterministic* cell (:func:`~baselines.experiments.cells.deterministic_cell`: no measurement
noise, a fixed target, a network whose links draw nothing, an operator that draws nothing, as
the default sweep's scripted and trained cells on the paper's target) gives the same episode for
every seed, so it runs one episode, the first seed, and its result says so (``deterministic``
True, ``episodes`` 1, ``seeds_represented`` every seed); ``target="random"``, a noisy scenario,
the ``jitter`` and ``lossy`` networks and the noisy human models run every seed.

``--joint-pd KD,...`` adds Remark 5's PD teleoperator (``controller="joint_pd"``,
:func:`~consensus_env.scenarios.teleoperator_scenario` with each damping K_D; the paper
configuration, no trained operator) as cells of the same grid, cache and table.
``--certificates`` also measures every episode's gain certificates
(:func:`baselines.experiments.evaluate.certificate_ratios`: Theorem 1's bounds, Remark 5's for
``joint_pd``): each episode's worst ratio measured / bound is stored in its cell file, and the
table gets a column with the cell's worst ratio and how many episodes had an applicable
certificate.  It re-runs every episode in a single env with every control period recorded,
about 3.3 times the default sweep's cost, so it is off by default.  A ratio above 1 (a bound
broken on a run that meets its assumptions) is a bug in the controller or in the bound: the
summary says so and the command exits 1.  Most bounds need the analytic plant (``--plant
analytic``); on the pymunk plant only the observer-loop rows of the dynamic controller apply.

``--quick`` (what CI runs) uses :data:`QUICK`: alpha in {10, 0.05, 0}, KI in {10, 0}, the zero
and PD operators, 1 episode of 10 s per cell.

Output in ``OUT`` (every file written atomically: a temporary file beside it, then
``os.replace``):

``OUT/cells/<cell>.json``
    one file per finished cell: its settings, the :func:`~baselines.experiments.evaluate.evaluate` result and
    the consensus trajectory of its first episode.  A rerun with the same ``OUT`` reuses every
    cell file whose settings match and computes only the others, so an interrupted sweep resumes
    where it stopped; cells with other settings (e.g. from a ``--quick`` run) are recomputed and
    overwritten.
``OUT/results.csv``, ``OUT/results.json``, ``OUT/results.md``
    one row per cell of the grid (see :data:`ROW_COLUMNS`), assembled from the cell files: every
    mean ``mean_<metric>`` (and ``gain``) with its 95 % Student-t confidence interval
    ``ci95_<metric>`` (``ci95_gain``) of the evaluation (None, an empty CSV field, with one
    episode, a deterministic cell's included; ``deterministic`` and ``seeds_represented`` say
    which seeds its one episode stands for).  The JSON adds the settings,
    units, the summary (with ``paired``: each trained cell's paired difference against PD on the
    same seeds, :func:`paired_with_pd`) and wall times; the Markdown the table (``mean [low,
    high]`` in every cell, ``[n/a]`` with one episode), the paired trained - PD table and the
    summary, whose means carry their intervals too (a deterministic cell's value stands alone,
    the footnote saying once that one episode stands for every seed; a deterministic trained - PD
    pair is the one exact difference of its two episodes, without an interval).
``OUT/figures/*.png``
    effort, shift and gain against alpha (log axis; alpha = 0 drawn at a marked position left of
    the axis break), the kinematic KI sweep (error bars: the 95 % confidence intervals), and the
    PD operator's consensus X and Y against time.

The paper's theory for this table: 1/alpha is the manipulability index (Theorem 1), so a given
operator moves the consensus further, with less effort, the smaller alpha is; alpha = 0 makes
the gain from force to equilibrium shift unbounded (any impulse leaves a permanent shift); the
PI servo's integral action (KI > 0) lowers it again (Sec. V-C).  :func:`summarise` checks these
statements on the numbers and says which hold.

The parts, each re-exported here: the grid, the cells and the cell files in
:mod:`baselines.experiments.cells`; the rows, tables and summary in
:mod:`baselines.experiments.tables`; the figures in :mod:`baselines.experiments.figures`; the
command's options, one :class:`BenchmarkConfig` field each, in
:mod:`baselines.experiments.benchmark_config`.  This module runs the sweep (:func:`benchmark`)
and the command line.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from consensus_env import backends
from consensus_env.cell import DYNAMIC, KINEMATIC
from consensus_env.files import atomic_write, atomic_write_text, require_matplotlib
from consensus_env.network import Network  # noqa: F401 - re-exported
from consensus_env.options import add_fields
from consensus_env.recording import encode  # noqa: F401 - re-exported
from consensus_env.scenarios import CONFIGURATIONS, paper_scenario  # noqa: F401 - re-exported

from ..arguments import (
    check_env_option,  # noqa: F401 - re-exported
    check_scenario_field,  # noqa: F401 - re-exported
    check_target,  # noqa: F401 - re-exported
)
from ..policies import registry  # noqa: F401 - re-exported
from .benchmark_config import DEFAULT_OUT, BenchmarkConfig, config_from_args
from .cells import (
    ALPHAS,
    CONFIGS,
    DEFAULT_EPISODES,
    DEFAULT_OPERATORS,
    FORMAT,
    KIS,
    OPERATORS,
    ROBUST_OPERATORS,  # noqa: F401 - re-exported
    SCRIPTED_OPERATORS,
    cell_name,
    check_duration,  # noqa: F401 - re-exported
    check_joint_pd_KDs,
    check_operators,
    deterministic_cell,
    evaluation_kwargs,  # noqa: F401 - re-exported
    grid,
    load_cell,  # noqa: F401 - re-exported
    run_cell,
    stored_cell,
    trained_alphas,
    trained_cells,
)
from .evaluate import METRICS, check_episodes, check_seed, evaluate, paired_difference  # noqa: F401 - re-exported
from .figures import write_figures
from .tables import (
    ROW_COLUMNS,
    cell_row,
    certificate_summary,
    ci_key,  # noqa: F401 - re-exported
    csv_text,
    format_markdown,
    paired_with_pd,
    summarise,
)

__all__ = [
    "benchmark",
    "grid",
    "run_cell",
    "deterministic_cell",
    "cell_name",
    "trained_cells",
    "trained_alphas",
    "check_joint_pd_KDs",
    "certificate_summary",
    "paired_with_pd",
    "summarise",
    "format_markdown",
    "add_arguments",
    "run",
    "BenchmarkConfig",
    "config_from_args",
    "ALPHAS",
    "KIS",
    "SCRIPTED_OPERATORS",
    "OPERATORS",
    "DEFAULT_OPERATORS",
    "QUICK",
    "DEFAULT_EPISODES",
    "DEFAULT_OUT",
    "ROW_COLUMNS",
    "FORMAT",
]

#: The reduced grid of ``--quick``.
QUICK = dict(alphas=(10.0, 0.05, 0.0), KIs=(10.0, 0.0), operators=("zero", "pd"), episodes=1, duration=10.0)
# the names these helpers had when they lived here
_atomic_write = atomic_write
_atomic_write_text = atomic_write_text
_check_operators = check_operators


# --- the sweep --------------------------------------------------------------------------------------
def benchmark(
    out_dir=DEFAULT_OUT,
    *,
    quick: bool = False,
    backend: str = "local",
    address: str | None = None,
    episodes: int | None = None,
    seed: int = 0,
    alphas=None,
    KIs=None,
    operators=None,
    duration=None,
    target="paper",
    plant: str | None = None,
    configs=None,
    network: str = "paper",
    workers: int | None = None,
    progress: bool = True,
    figures: bool = True,
    joint_pd_KDs=(),
    certificates: bool = False,
    weights=None,
) -> dict:
    """Run the sweep into ``out_dir`` (resuming from its finished cells); return the results payload.

    ``quick``: the reduced grid :data:`QUICK` (its values are the defaults of ``alphas``, ``KIs``,
    ``operators``, ``episodes`` and ``duration``; explicit arguments override them).  ``alphas``
    (dynamic, default :data:`ALPHAS`) and ``KIs`` (kinematic at alpha = 0, default :data:`KIS`;
    empty: none); ``operators`` (default: scripted plus trained where a model ships);
    ``episodes`` per cell (default :data:`DEFAULT_EPISODES`), seeds ``seed``, ``seed + 1``, ...;
    ``duration``: episode length after the warm-up (None: the env's 30 s); ``target``: "paper",
    "random" or (x, y); ``plant``: None (the env's, pymunk) or one of
    :data:`consensus_env.scenarios.PLANTS`.  ``backend``: "local" (``workers`` processes, default ``min(2, CPUs)``;
    1 runs in this process) or "ray" (``address`` of a cluster, else a local instance).
    ``configs``: the configurations to report (default :data:`CONFIGS`, both; ``--quick``: the
    paper's only); the robust one runs the operators of :data:`ROBUST_OPERATORS` and gets a table
    of its own (the summary and figures are the paper configuration's).
    ``progress`` shows a tqdm bar; ``figures`` writes the PNGs (needs matplotlib).
    ``joint_pd_KDs``: dampings K_D of Remark 5's teleoperator cells (default none; each inside
    the preset's delay condition, :func:`~baselines.experiments.cells.check_joint_pd_KDs`);
    ``certificates``: measure every episode's gain certificates (a table column; see the module doc).
    ``weights``: the reward terms' weights (a mapping term -> weight; None: the env's), which
    move the returns (and the failure price) and nothing else; a finished cell of other weights
    is recomputed.

    Returns the dict written to ``results.json``: ``rows`` (see :data:`ROW_COLUMNS`),
    ``summary``, ``settings``, ``units``, ``notes``, ``figures``, ``cells`` (computed/reused
    names) and ``wall_time``.  Invalid arguments (an ``out_dir`` that is an existing file among
    them) raise ValueError naming the parameter before anything runs or is written; the
    temporaries a killed sweep left in ``out_dir`` are removed.
    """
    start = time.perf_counter()
    q = QUICK if quick else {}
    cells, notes = grid(
        alphas=q.get("alphas", ALPHAS) if alphas is None else alphas,
        KIs=q.get("KIs", KIS) if KIs is None else KIs,
        operators=q.get("operators") if operators is None else operators,
        episodes=q.get("episodes", DEFAULT_EPISODES) if episodes is None else episodes,
        seed=seed,
        duration=q.get("duration") if duration is None else duration,
        target=target,
        plant=plant,
        configs=(("paper",) if quick else CONFIGS) if configs is None else tuple(configs),
        network=network,
        joint_pd_KDs=joint_pd_KDs,
        certificates=certificates,
        weights=weights,
    )
    backends.check_options(backend, workers, address)
    backends.check_output_dir(out_dir, "out_dir")
    if figures:
        require_matplotlib()
    out = backends.prepare_output_dir(out_dir, "out_dir")
    cell_dir = backends.prepare_output_dir(out / "cells", "out_dir")

    names = [cell_name(s) for s in cells]
    if len(set(names)) != len(names):  # cannot happen with validated grids; guard the file layout
        raise ValueError(f"cell names collide: {names}")
    # cells/<name>.json holds the cell itself (its settings inside), reused when they are these
    stored, computed = backends.run_cached(
        run_cell,
        dict(zip(names, cells)),
        cell_dir,
        pack=lambda settings, data: data,
        unpack=stored_cell,
        json_kwargs={"allow_nan": False},
        progress=progress,
        desc="benchmark",
        unit="cell",
        backend=backend,
        workers=workers,
        address=address,
    )
    sweep_time = time.perf_counter() - start

    ordered = [stored[name] for name in names]
    rows = [cell_row(c) for c in ordered]
    paper_rows = [r for r in rows if r["config"] == "paper"]
    paper_cells = [c for c in ordered if c["settings"]["config"] == "paper"]
    summary = summarise(paper_rows, paired_with_pd(paper_cells))
    fig_paths = (
        [p.relative_to(out).as_posix() for p in write_figures(out / "figures", paper_rows, paper_cells)]
        if figures
        else []
    )
    s0 = cells[0]
    payload = {
        "note": (
            "Manipulability benchmark of consensus_env (baselines.benchmark). The interaction graph "
            "(the paper's Fig. 1) and q0 are a documented reconstruction, not in the paper's text."
        ),
        "settings": {
            "quick": bool(quick),
            "configs": list(dict.fromkeys(s["config"] for s in cells)),
            "alphas": sorted({s["alpha"] for s in cells if s["controller"] == DYNAMIC}, reverse=True),
            "KIs": sorted({s["KI"] for s in cells if s["controller"] == KINEMATIC}, reverse=True),
            "joint_pd_KDs": list(dict.fromkeys(s["KD"] for s in cells if s["controller"] == "joint_pd")),
            "certificates": bool(certificates),
            "operators": list(dict.fromkeys(s["operator"] for s in cells)),
            "episodes": s0["episodes"],
            "seed": s0["seed"],
            "duration": ordered[0]["result"]["duration"],
            "target": s0["target"],
            "plant": ordered[0]["result"]["plant"],
            "network": network,
            "weights": s0.get("weights"),
            "engage_time": ordered[0]["result"]["engage_time"],
            "backend": backend,
            "address": address,
        },
        "units": {k: u for k, u in ROW_COLUMNS.items() if u},
        "notes": notes,
        "rows": rows,
        "summary": summary,
        "figures": fig_paths,
        "cells": {"computed": computed, "reused": [n for n in names if n not in computed]},
        "wall_time": {
            "sweep": sweep_time,
            "total": time.perf_counter() - start,
            "cells": {n: stored[n]["wall_time"] for n in names},
        },
    }
    _atomic_write_text(out / "results.json", json.dumps(payload, indent=2, allow_nan=False) + "\n")
    _atomic_write_text(out / "results.csv", csv_text(rows))
    _atomic_write_text(out / "results.md", format_markdown(rows, summary))
    return payload


# --- command line -------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``consensus-env benchmark``: the fields of :class:`BenchmarkConfig`."""
    add_fields(parser, BenchmarkConfig)


def run(args: argparse.Namespace) -> int:
    """Run the sweep; print the table and the summary.  Exit 1 if an episode did not end "ok" or a
    gain certificate fails (``--certificates``), 2 on a usage problem or a missing dependency."""
    prog = "consensus-env benchmark"
    start = time.perf_counter()
    cfg = config_from_args(args)
    try:
        payload = benchmark(**cfg.kwargs())
    except (ImportError, ValueError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    for note in payload["notes"]:
        print(note)
    print(format_markdown(payload["rows"], payload["summary"]))
    out = Path(cfg.out)
    c = payload["cells"]
    print(
        f"Wrote {out / 'results.csv'}, results.json, results.md"
        + ("" if cfg.no_figures else " and figures/*.png")
        + f" in {time.perf_counter() - start:.1f} s ({len(c['computed'])} cell(s) computed, "
        f"{len(c['reused'])} reused from {out / 'cells'})."
    )
    bad = [r for r in payload["rows"] if not r["all_ok"]]
    if bad:
        print(
            f"{prog}: {len(bad)} cell(s) have episodes that did not end 'ok' (see the status column)", file=sys.stderr
        )
        return 1
    held, text = certificate_summary(payload["rows"])
    if held is False:
        print(f"{prog}: {text}", file=sys.stderr)
        return 1
    return 0
