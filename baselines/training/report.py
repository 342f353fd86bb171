"""Training runs aggregated the way deep-RL papers report them (Agarwal et al., "Deep RL at the
edge of the statistical precipice", NeurIPS 2021), with their library, ``rliable``.

``consensus-env rl-report RUN_DIR ... --out DIR`` reads the run directories that ``consensus-env
train`` writes (``settings.json`` and ``learning_curve.csv``; a directory that holds run
directories is searched one level down) and scores every run by its **return over PD**:

    score = R_final - R_PD

the final deterministic evaluation's mean return minus the paper's PD human's on the run's own
held-out seeds (both in ``settings.json``: ``final_eval`` and ``pd_reference``), so 0 is PD and a
score above 0 beats it.  The tasks are the cells (controller, alpha, KI) of the runs; every
algorithm must have runs on the same cells, and the same number of runs on each (the report
keeps the first ``n`` runs by seed, ``n`` the smallest count, and says so).  PD itself enters as
an algorithm whose score is 0 on every run and cell.

For each algorithm it reports, with 95 % stratified-bootstrap intervals (``rliable.library.
get_interval_estimates``, seeded): the interquartile mean (IQM), the mean and the median of the
scores; the performance profile (the fraction of runs x cells whose score exceeds tau); the
probability of improvement of each algorithm over each other and over PD (``rliable.metrics.
probability_of_improvement``); and the IQM learning curve over the evaluations, against agent
steps and against training wall time (a run's wall time at an evaluation is its steps times its
``train_seconds / timesteps_done``).  Files: ``report.json``, ``report.md``,
``performance_profile.png``, ``learning_curves.png``.

rliable 1.2 pins ``arch < 8``, and arch 7 does not import beside pandas 3: the ``report`` extra
asks for ``pandas < 3`` until that changes.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
from pathlib import Path

import numpy as np

from consensus_env.files import agg_figure, atomic_write_bytes, atomic_write_text, png_bytes
from consensus_env.options import OUT, SEED

__all__ = ["load_run", "load_runs", "score_matrices", "report", "format_markdown", "add_arguments", "run"]

#: Bootstrap replications of every interval (``--reps``).
REPS = 2000


def _task(cfg: dict) -> str:
    name = f"{cfg['controller']} alpha={float(cfg['alpha']):g}"
    return name + ("" if cfg.get("KI") is None else f" KI={float(cfg['KI']):g}")


def load_run(path) -> dict:
    """One run directory: its algorithm, cell, seed, score and learning curve (ValueError naming
    the directory when a file is missing or is not a run's)."""
    path = Path(path)
    try:
        settings = json.loads((path / "settings.json").read_text(encoding="utf-8"))
        cfg = settings["config"]
        with open(path / "learning_curve.csv", newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
        steps = np.array([float(r["timesteps"]) for r in rows])
        returns = np.array([float(r["mean_return"]) for r in rows])
        final, pd = float(settings["final_eval"]["mean_return"]), float(settings["pd_reference"]["mean_return"])
        seconds, done = float(settings["train_seconds"]), float(settings["timesteps_done"])
        out = dict(path=str(path), algo=str(cfg["algo"]), task=_task(cfg), seed=int(cfg["seed"]))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path} is not a training run of consensus-env train ({type(exc).__name__}: {exc})") from None
    if not rows or not all(map(math.isfinite, (final, pd, *returns))):
        raise ValueError(f"{path}: its learning curve is empty or its returns are not finite")
    return dict(
        out,
        score=final - pd,
        pd_return=pd,
        steps=steps,
        curve=returns - pd,
        wall=steps * (seconds / done if done > 0 else 0.0),
    )


def load_runs(paths) -> list[dict]:
    """Every run in ``paths`` (run directories, or directories of run directories)."""
    runs = []
    for p in map(Path, paths):
        if (p / "settings.json").is_file():
            runs.append(load_run(p))
        elif p.is_dir() and any((c / "settings.json").is_file() for c in p.iterdir()):
            runs += [load_run(c) for c in sorted(p.iterdir()) if (c / "settings.json").is_file()]
        else:
            raise ValueError(f"{p} is neither a training run (no settings.json) nor a directory of runs")
    if not runs:
        raise ValueError("no training runs given")
    return runs


def score_matrices(runs: list[dict]) -> dict:
    """``{"tasks", "runs", "scores": {algo: (runs, tasks)}, "curves": {algo: (runs, tasks, evals)},
    "steps": {algo: (evals,)}, "wall": {algo: (evals,)}, "kept": {algo: {task: [seeds]}}}``, PD
    included in the scores as zeros."""
    algos = sorted({r["algo"] for r in runs})
    tasks = sorted({r["task"] for r in runs})
    by = {
        (a, t): sorted((r for r in runs if r["algo"] == a and r["task"] == t), key=lambda r: r["seed"])
        for a in algos
        for t in tasks
    }
    missing = [f"{a} on {t}" for (a, t), rs in by.items() if not rs]
    if missing:
        raise ValueError(f"every algorithm needs runs on every cell: no runs of {', '.join(missing)}")
    n = min(len(rs) for rs in by.values())
    steps = {}
    for a in algos:  # one algorithm's runs evaluate at the same steps (another's may differ)
        first = by[a, tasks[0]][0]
        for t in tasks:
            for r in by[a, t][:n]:
                if not np.array_equal(r["steps"], first["steps"]):
                    raise ValueError(f"{r['path']}: its evaluations are at other steps than {first['path']}'s")
        steps[a] = first["steps"]
    scores = {a: np.array([[by[a, t][i]["score"] for t in tasks] for i in range(n)]) for a in algos}
    curves = {a: np.array([[by[a, t][i]["curve"] for t in tasks] for i in range(n)]) for a in algos}
    wall = {a: np.mean([[by[a, t][i]["wall"] for t in tasks] for i in range(n)], axis=(0, 1)) for a in algos}
    if "pd" not in scores:
        scores["pd"] = np.zeros((n, len(tasks)))
    kept = {a: {t: [r["seed"] for r in by[a, t][:n]] for t in tasks} for a in algos}
    return dict(tasks=tasks, runs=n, scores=scores, curves=curves, steps=steps, wall=wall, kept=kept)


@contextlib.contextmanager
def _seeded_global_numpy(seed: int):
    """rliable 1.2 draws its stratified resamples from numpy's global generator
    (``np.random.choice`` in ``StratifiedBootstrap.update_indices``; its ``random_state`` reaches
    only arch, whose draws it replaces): seed that generator for the report and restore its
    state afterwards, so the intervals are reproducible and nothing else's randomness moves."""
    saved = np.random.get_state()  # noqa: NPY002 - the global generator rliable uses
    np.random.set_state(np.random.RandomState(seed).get_state())  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(saved)  # noqa: NPY002


def report(runs: list[dict], *, reps: int = REPS, seed: int = 0) -> dict:
    """The aggregate report (see the module doc) of ``runs`` (:func:`load_runs`)."""
    import rliable  # noqa: F401 - an ImportError before any work when the report extra is missing

    if not isinstance(reps, int) or isinstance(reps, bool) or reps < 100:
        raise ValueError(f"reps must be an integer >= 100, got {reps!r}")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    m = score_matrices(runs)
    with _seeded_global_numpy(seed):
        return _report(m, reps, seed)


def _report(m: dict, reps: int, seed: int) -> dict:
    from rliable import library as rly
    from rliable import metrics

    scores = m["scores"]

    def agg(x):
        return np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x), metrics.aggregate_median(x)])

    point, ci = rly.get_interval_estimates(scores, agg, reps=reps)
    aggregates = {
        a: {
            k: {"value": float(point[a][j]), "ci95": [float(v) for v in ci[a][:, j]]}
            for j, k in enumerate(("iqm", "mean", "median"))
        }
        for a in scores
    }
    pairs = {f"{x} > {y}": (scores[x], scores[y]) for x in scores for y in scores if x != y}
    poi, poi_ci = rly.get_interval_estimates(pairs, metrics.probability_of_improvement, reps=reps)
    everything = np.concatenate([s.ravel() for s in scores.values()])
    taus = np.linspace(everything.min(), everything.max(), 41) if np.ptp(everything) > 0 else everything[:1]

    def profile(x):  # the run-score distribution: the fraction of runs x cells above each tau
        return np.array([np.mean(x > t) for t in taus])

    prof, prof_ci = rly.get_interval_estimates(scores, profile, reps=reps)
    curves = {}
    for a, c in m["curves"].items():
        k = c.shape[-1]
        est, est_ci = rly.get_interval_estimates(
            {a: [c[..., e] for e in range(k)]},
            lambda *xs: np.array([metrics.aggregate_iqm(x) for x in xs]),
            reps=reps,
        )
        curves[a] = {
            "steps": m["steps"][a].tolist(),
            "wall_seconds": m["wall"][a].tolist(),
            "iqm": est[a].tolist(),
            "ci95": est_ci[a].tolist(),
        }
    return {
        "score": "final mean return minus PD's on the run's held-out seeds (0 = PD)",
        "tasks": m["tasks"],
        "runs_per_task": m["runs"],
        "note": SINGLE_RUN_NOTE if m["runs"] == 1 else None,
        "kept_seeds": m["kept"],
        "reps": reps,
        "seed": seed,
        "aggregates": aggregates,
        "probability_of_improvement": {
            p: {"value": float(np.ravel(poi[p])[0]), "ci95": [float(v) for v in np.ravel(poi_ci[p])]} for p in pairs
        },
        "performance_profile": {
            "tau": taus.tolist(),
            **{a: {"fraction": prof[a].tolist(), "ci95": prof_ci[a].tolist()} for a in scores},
        },
        "learning_curves": curves,
        "scores": {a: s.tolist() for a, s in scores.items()},
    }


#: Said (in the JSON and the markdown) when every cell has one run per algorithm.
SINGLE_RUN_NOTE = (
    "one run per cell: the stratified bootstrap resamples runs within each cell, so every interval is "
    "a single point and says nothing of the spread over training seeds; train more seeds per cell"
)


def _ci(d: dict) -> str:
    return f"{d['value']:+.3f} [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}]"


def format_markdown(rep: dict) -> str:
    a = rep["aggregates"]
    lines = [
        f"Scores: {rep['score']}; {rep['runs_per_task']} run(s) per cell on {len(rep['tasks'])} cell(s) "
        f"({', '.join(rep['tasks'])}); 95 % stratified-bootstrap intervals ({rep['reps']} replications, seed {rep['seed']}).",
        *([] if not rep.get("note") else ["", f"**Note:** {rep['note']}."]),
        "",
        "| algorithm | IQM | mean | median |",
        "|---|---|---|---|",
    ]
    lines += [f"| {k} | {_ci(v['iqm'])} | {_ci(v['mean'])} | {_ci(v['median'])} |" for k, v in a.items()]
    lines += ["", "| probability of improvement | estimate [95 % interval] |", "|---|---|"]
    lines += [
        f"| P({p}) | {v['value']:.3f} [{v['ci95'][0]:.3f}, {v['ci95'][1]:.3f}] |"
        for p, v in rep["probability_of_improvement"].items()
    ]
    return "\n".join(lines) + "\n"


def _figures(rep: dict, out: Path) -> None:
    fig = agg_figure(figsize=(6, 4), layout="constrained")
    ax = fig.add_subplot()
    prof = rep["performance_profile"]
    for k in rep["aggregates"]:
        ax.plot(prof["tau"], prof[k]["fraction"], label=k)
        ax.fill_between(prof["tau"], *prof[k]["ci95"], alpha=0.2)
    ax.set(xlabel="score tau (return over PD)", ylabel="fraction of runs with score > tau", title="Performance profile")
    ax.legend()
    atomic_write_bytes(out / "performance_profile.png", png_bytes(fig))
    fig = agg_figure(figsize=(10, 4), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    curves = rep["learning_curves"]
    for k in rep["aggregates"]:
        if k not in curves:
            continue
        for ax, x in zip(axes, (curves[k]["steps"], curves[k]["wall_seconds"])):
            ax.plot(x, curves[k]["iqm"], label=k)
            ax.fill_between(x, *curves[k]["ci95"], alpha=0.2)
    axes[0].set(xlabel="agent steps", ylabel="IQM return over PD")
    axes[1].set(xlabel="training wall time (s)")
    axes[0].legend()
    atomic_write_bytes(out / "learning_curves.png", png_bytes(fig))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "runs", nargs="+", metavar="RUN_DIR", help="run directories of consensus-env train (or directories of them)"
    )
    OUT.add(parser, required=True, help="output directory (report.json, report.md, figures)")
    parser.add_argument("--reps", type=int, default=REPS, help="bootstrap replications (default %(default)s)")
    SEED.add(parser, default=0, help="seed of the bootstrap")


def run(args: argparse.Namespace) -> int:
    prog = "consensus-env rl-report"
    try:
        rep = report(load_runs(args.runs), reps=args.reps, seed=args.seed)
    except ImportError as exc:
        print(f"{prog}: needs rliable (pip install 'consensus_env[report]'): {exc}")
        return 2
    except ValueError as exc:
        print(f"{prog}: {exc}")
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "report.json", json.dumps(rep, indent=1) + "\n")
    text = format_markdown(rep)
    atomic_write_text(out / "report.md", text)
    _figures(rep, out)
    print(text + f"\nWrote {out}/report.json, report.md, performance_profile.png, learning_curves.png")
    return 0
