"""The trained operators of every cell, their acceptance against PD, and the effort-accuracy
frontier: one resumable grid of training runs and evaluations.

    consensus-env frontier [--algo cmaes|ppo|sac] [--out runs/frontier] [--alphas 10,1,...]
        [--KIs 10,1,0] [--w-efforts 1e-4,1e-3,1e-2,1e-1] [--seeds 1,2,3] [--timesteps N]
        [--backend local|ray] [--workers N] [--address ADDR] [--ship]

What it runs (every run is ``consensus-env train --algo ALGO`` with its defaults: random
targets, PD as the base; on the plant ``--plant``, analytic by default, at ``--substeps``).
``--algo`` chooses the learner (:data:`ALGO_DEFAULTS`): ``cmaes`` (the default: the linear
operators, three seeds, the whole frontier), or ``ppo``/``sac`` (stable-baselines3 with
``consensus-env train``'s defaults; one seed and only the env's effort weight unless
``--seeds``/``--w-efforts`` say otherwise; a run is exactly the plain
``consensus-env train --algo ppo --alpha A --timesteps T --seed S``):

* **cells**: every cell of the benchmark's sweep (dynamic alpha in :data:`ALPHAS`, kinematic
  KI in :data:`KIS` at alpha = 0), one run per seed of ``--seeds`` at the env's effort weight
  (:data:`SHIP_W_EFFORT`, 1e-3): the learning curves with a band over the seeds; the run of the
  first seed is the cell's shipped operator (``--ship`` copies it to ``baselines/models/``).
* **frontier**: every cell at the other effort weights of ``--w-efforts``, the first seed
  only.
* **acceptance** (each cell's shipped run): the trained operator and PD on the same
  ``--accept-episodes`` held-out random-target episodes (seeds from :data:`ACCEPT_SEED`),
  on each plant of ``--accept-plants`` (pymunk and analytic); the paired difference of the
  returns with its 95 % t interval.
* **frontier points**: every frontier run, PD and the zero operator in each cell, on
  ``--frontier-episodes`` held-out episodes (seeds from :data:`FRONTIER_SEED`) on the training
  plant: mean effort ``int ||F||^2 dt`` against mean tracking cost ``int ||c - x_h||^2 dt`` and
  mean final distance.

The seeds of the three sets are disjoint: training draws from [1 000 000, 2**31), the runs'
learning curves use 10 000.., the acceptance 20 000.., the frontier points 30 000...

Files in ``OUT``: ``runs/<run>/`` (each run's files, as ``consensus-env train`` writes them),
``evals/<name>.json`` (each evaluation), ``acceptance.md``/``frontier.md`` (tables),
``frontier.png``, ``learning_curves.png`` and ``summary.json``.  A rerun reuses every run and
evaluation whose settings (and model file) match, so an interrupted grid resumes where it
stopped.  Workers (local processes or Ray tasks) return file contents; only this process writes
into ``OUT``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from consensus_env import backends
from consensus_env.cell import KINEMATIC, Cell, sweep_cells
from consensus_env.files import atomic_write_bytes, atomic_write_text
from consensus_env.options import ADDRESS, BACKEND, NO_PROGRESS, OUT, PLANT, WORKERS
from consensus_env.scenarios import PLANTS

from ..arguments import SHIP, SUBSTEPS, TIMESTEPS, arg_float_list, arg_int, arg_int_list
from ..experiments.benchmark import ALPHAS, KIS
from ..experiments.evaluate import confidence_interval, evaluate, paired_difference
from ..policies.trained import with_metadata
from .config import TRAIN_SEED_LOW
from .frontier_tables import acceptance_table, frontier_table, plot_curves, plot_frontier

__all__ = [
    "ALPHAS",
    "KIS",
    "W_EFFORTS",
    "SEEDS",
    "SHIP_W_EFFORT",
    "DEFAULT_TIMESTEPS",
    "ACCEPT_SEED",
    "FRONTIER_SEED",
    "ALGOS",
    "ALGO_DEFAULTS",
    "Cell",
    "plan_runs",
    "frontier",
    "add_arguments",
    "run",
]

W_EFFORTS = (1e-4, 1e-3, 1e-2, 1e-1)
#: The learners of the grid.
ALGOS = ("cmaes", "ppo", "sac")
#: The env's effort weight: the shipped operators are trained (and accepted) at it.
SHIP_W_EFFORT = 1e-3
SEEDS = (1, 2, 3)
#: Agent steps per run: 25 CMA-ES generations of 12 candidates x 8 episodes of 600 steps (the
#: held-out return levels off after about 15 generations at alpha = 0.05 and 10).
DEFAULT_TIMESTEPS = 25 * 12 * 8 * 600
ACCEPT_SEED = 20_000
ACCEPT_EPISODES = 100
FRONTIER_SEED = 30_000
FRONTIER_EPISODES = 32
DEFAULT_OUT = "runs/frontier"
#: Per learner: agent steps per run, training seeds, effort weights and output directory of a
#: grid that names none.  PPO and SAC: the budgets at which ``consensus-env train``'s defaults
#: pass PD at alpha = 0.05 (docs/training.md), one seed, the env's effort weight only.
ALGO_DEFAULTS = {
    "cmaes": {"timesteps": DEFAULT_TIMESTEPS, "seeds": SEEDS, "w_efforts": W_EFFORTS, "out": DEFAULT_OUT},
    "ppo": {"timesteps": 1_200_000, "seeds": (1,), "w_efforts": (1e-3,), "out": "runs/frontier_ppo"},
    "sac": {"timesteps": 200_000, "seeds": (1,), "w_efforts": (1e-3,), "out": "runs/frontier_sac"},
}


def cells(alphas=ALPHAS, KIs=KIS) -> list[Cell]:
    return sweep_cells(alphas, KIs)


def _run_dir(cell: Cell, w_effort: float, seed: int) -> str:
    return f"{cell.name}__w{w_effort:g}__seed{seed}"


def plan_runs(alphas, KIs, w_efforts, seeds, timesteps, plant="analytic", substeps=1, algo="cmaes") -> dict:
    """``{run directory name: TrainConfig}`` of the grid (see the module doc).  For PPO and SAC
    a run on the training plant's defaults (analytic, one substep) is the plain ``consensus-env
    train`` command's configuration (no env options recorded)."""
    from .config import TRAIN_ENV, TRAIN_SUBSTEPS, TrainConfig

    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    env = {"plant": plant, **({} if substeps is None else {"substeps": substeps})}
    plain = {"plant": TRAIN_ENV["plant"], "substeps": TRAIN_SUBSTEPS.get(TRAIN_ENV["plant"])}
    if algo != "cmaes" and all(plain[k] == v for k, v in env.items()):
        env = {}
    runs = {}
    for cell in cells(alphas, KIs):
        for seed in seeds:
            cfg = TrainConfig(algo=algo, seed=seed, timesteps=timesteps, env_kwargs={**env}, **cell.options())
            runs[_run_dir(cell, SHIP_W_EFFORT, seed)] = cfg
    for cell in cells(alphas, KIs):
        for w in w_efforts:
            if w != SHIP_W_EFFORT:
                cfg = TrainConfig(
                    algo=algo,
                    seed=seeds[0],
                    timesteps=timesteps,
                    env_kwargs={**env, "w_effort": w},
                    **cell.options(),
                )
                runs[_run_dir(cell, w, seeds[0])] = cfg
    return runs


# --- workers (pure functions of their task; they return file contents) -----------------------------
def _train_task(cfg) -> dict:
    from .run import train_config

    with tempfile.TemporaryDirectory() as tmp:
        train_config(cfg, Path(tmp) / "run", progress=False)
        root = Path(tmp) / "run"
        return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _evaluate_task(task: dict) -> dict:
    operator = task["operator"]
    if isinstance(operator, dict) and "model_zip" in task:  # an SB3 model's bytes (a worker may not see OUT)
        import torch

        from ..policies.trained import trained_policy

        torch.set_num_threads(1)  # one worker per core
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "model.zip"
            path.write_bytes(task["model_zip"])
            operator = trained_policy(path=path)
    elif isinstance(operator, dict):  # a trained operator's parameters (a worker may not see OUT)
        from ..policies.linear import LinearOperator
        from ..policies.scripted import base_policy

        operator = LinearOperator(operator["weights"], operator["bias"], base_policy(operator["base"]))
    result = evaluate(operator, seeds=task["seeds"], target="random", **task["options"])
    per = [
        {k: e[k] for k in ("seed", "target", "return", "effort_l2", "final_distance", "failed")}
        for e in result["per_episode"]
    ]
    return {
        **{k: result[k] for k in ("returns", "failures", "episodes", "seeds")},
        "operator": task["label"],
        **{k: v for k, v in result.items() if k.startswith(("mean_", "std_", "ci95_"))},
        "per_episode": per,
    }


# --- the grid -------------------------------------------------------------------------------------
def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _model_file(algo: str) -> str:
    """The model file of a run directory: ``model.json`` (CMA-ES) or ``model.zip`` (SB3)."""
    from ..policies.trained import SUFFIX

    return "model" + SUFFIX[algo]


def _done_run(out: Path, name: str, cfg) -> bool:
    settings = out / "runs" / name / "settings.json"
    if not settings.is_file() or not (out / "runs" / name / _model_file(cfg.algo)).is_file():
        return False
    try:
        return json.loads(settings.read_text()).get("config") == cfg.to_json()
    except ValueError:
        return False


def relocate(files: dict, cfg, run_dir: Path) -> dict:
    """A run's files (name -> bytes) with the command and file paths of ``settings.json`` and
    the model's record (``model.json``, or an SB3 ``model.zip``'s ``consensus_env.json``
    member) naming ``run_dir`` (a worker trains in a temporary directory)."""
    files = dict(files)

    def moved(record: dict) -> dict:
        record = {**record, "command": cfg.command(run_dir)}
        if "files" in record:
            record["files"] = {k: str(run_dir / Path(v).name) for k, v in record["files"].items()}
        return record

    for rel in ("model.json", "settings.json"):
        if rel in files:
            indent = 1 if rel == "model.json" else 2
            record = moved(json.loads(files[rel]))
            files[rel] = (json.dumps(record, indent=indent, sort_keys=True, allow_nan=False) + "\n").encode()
    if "model.zip" in files:  # an SB3 model: its metadata member
        from ..policies.trained import read_model_zip

        files["model.zip"] = with_metadata(files["model.zip"], moved(read_model_zip(files["model.zip"])["metadata"]))
    return files


def _check_disjoint(ranges) -> None:
    """ValueError unless the seed sets of the grid (training, learning curves, acceptance,
    frontier points) are pairwise disjoint (runs share their learning-curve seeds)."""
    distinct = sorted({(r.start, r.stop) for r in ranges})
    for (a0, a1), (b0, b1) in zip(distinct, distinct[1:]):
        if b0 < a1:
            raise ValueError(f"seed sets {a0}..{a1 - 1} and {b0}..{b1 - 1} overlap: fewer episodes, or other seeds")


def _model_record(path: Path) -> dict:
    """What an evaluation needs of a trained operator's file: its parameters and base (a
    CMA-ES ``.json``), or for an SB3 ``.zip`` the file's algorithm (the worker gets its bytes)."""
    if path.suffix == ".zip":
        from ..policies.trained import read_model_zip

        return {"algo": read_model_zip(path)["algo"]}
    record = json.loads(path.read_text())
    return {"weights": record["weights"], "bias": record["bias"], "base": record["base"]}


def frontier(
    out=None,
    *,
    algo: str = "cmaes",
    alphas=ALPHAS,
    KIs=KIS,
    w_efforts=None,
    seeds=None,
    timesteps: int | None = None,
    plant: str = "analytic",
    substeps: int | None = 1,
    accept_episodes: int = ACCEPT_EPISODES,
    accept_plants=PLANTS,
    frontier_episodes: int = FRONTIER_EPISODES,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    ship: bool = False,
    progress: bool = True,
) -> dict:
    """Run the grid of ``algo`` into ``out`` (resuming); return the summary (also
    ``out/summary.json``).  ``out``, ``w_efforts``, ``seeds`` and ``timesteps`` default to
    ``ALGO_DEFAULTS[algo]``."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    defaults = ALGO_DEFAULTS[algo]
    out = defaults["out"] if out is None else out
    w_efforts = defaults["w_efforts"] if w_efforts is None else w_efforts
    seeds = defaults["seeds"] if seeds is None else seeds
    timesteps = defaults["timesteps"] if timesteps is None else timesteps
    backends.check_options(backend, workers, address)
    for name, values in (("seeds", seeds), ("w_efforts", w_efforts)):
        if not values or len(set(values)) != len(values):
            raise ValueError(f"{name} must name at least one value, each once, got {list(values)!r}")
    if SHIP_W_EFFORT not in w_efforts:
        raise ValueError(f"w_efforts must include the env's {SHIP_W_EFFORT:g} (the shipped operators' weight)")
    bad = [p for p in accept_plants if p not in PLANTS]
    if bad or not accept_plants:
        raise ValueError(f"accept_plants must name plants from {PLANTS}, got {list(accept_plants)!r}")
    for name, values in (("alphas", alphas), ("KIs", KIs)):
        if len(set(values)) != len(tuple(values)):
            raise ValueError(f"{name} contains a value more than once: {list(values)!r}")
    if not alphas and not KIs:
        raise ValueError("the grid is empty: give at least one alpha or one KI")
    from consensus_env.envs.core import make_config

    # every value is checked by the env's own rules before any run starts
    for a in alphas:
        make_config(alpha=a)
    for k in KIs:
        make_config(controller=KINEMATIC, alpha=0.0, KI=k)
    for w in w_efforts:
        make_config(w_effort=w)
    make_config(plant=plant, **({} if substeps is None else {"substeps": substeps}))
    for name, value in (("accept_episodes", accept_episodes), ("frontier_episodes", frontier_episodes)):
        if not isinstance(value, int) or isinstance(value, bool) or not 2 <= value <= 10_000:
            raise ValueError(f"{name} must be an integer in [2, 10000] (a paired interval needs two), got {value!r}")
    if substeps is not None and (not isinstance(substeps, int) or isinstance(substeps, bool) or substeps < 1):
        raise ValueError(f"substeps must be None or a positive integer, got {substeps!r}")
    runs = plan_runs(alphas, KIs, w_efforts, seeds, timesteps, plant, substeps, algo)
    held = [range(ACCEPT_SEED, ACCEPT_SEED + accept_episodes), range(FRONTIER_SEED, FRONTIER_SEED + frontier_episodes)]
    held += [cfg.eval_seeds for cfg in runs.values()]
    _check_disjoint(held + [range(TRAIN_SEED_LOW, 2**31)])
    out = backends.check_output_dir(out, "out")
    backends.prepare_output_dir(out, "out")
    t0 = time.perf_counter()

    todo = [name for name, cfg in runs.items() if not _done_run(out, name, cfg)]
    names = {id(runs[n]): n for n in todo}
    bar = _bar(progress, len(todo), "train")

    def on_trained(cfg, files):
        run_dir = out / "runs" / names[id(cfg)]
        if run_dir.exists():
            shutil.rmtree(run_dir)
        files = relocate(files, cfg, run_dir)
        for rel, data in files.items():
            (run_dir / rel).parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(run_dir / rel, data)
        if bar is not None:
            bar.update(1)

    backends.run_tasks(
        _train_task, [runs[n] for n in todo], on_trained, backend=backend, workers=workers, address=address
    )
    if bar is not None:
        bar.close()
    train_seconds = time.perf_counter() - t0

    # evaluations
    evals: dict[str, dict] = {}
    env = {"plant": plant, **({} if substeps is None else {"substeps": substeps})}
    accept_seeds = list(range(ACCEPT_SEED, ACCEPT_SEED + accept_episodes))
    point_seeds = list(range(FRONTIER_SEED, FRONTIER_SEED + frontier_episodes))
    from ..policies import trained as shipped

    for cell in cells(alphas, KIs):
        model = out / "runs" / _run_dir(cell, SHIP_W_EFFORT, seeds[0]) / _model_file(algo)
        # a deep operator is also paired against the cell's shipped CMA-ES operator (the linear baseline)
        linear = shipped.MODELS_DIR / shipped.shipped_name("cmaes", cell)
        against = {"trained": model, "pd": "pd", **({"cmaes": linear} if algo != "cmaes" and linear.is_file() else {})}
        for p in accept_plants:
            # each plant at its own default substeps (10 per control period), not the training's
            opts = {**cell.options(), "plant": p}
            for op, operator in against.items():
                evals[f"accept__{cell.name}__{p}__{op}"] = {
                    "operator": operator,
                    "label": op,
                    "options": opts,
                    "seeds": accept_seeds,
                }
    for cell in cells(alphas, KIs):
        for w in w_efforts:
            model = out / "runs" / _run_dir(cell, w, seeds[0]) / _model_file(algo)
            evals[f"point__{cell.name}__w{w:g}"] = {
                "operator": model,
                "label": f"trained, w_effort {w:g}",
                "options": {**cell.options(), **env},
                "seeds": point_seeds,
            }
        for op in ("pd", "zero"):
            evals[f"point__{cell.name}__{op}"] = {
                "operator": op,
                "label": op,
                "options": {**cell.options(), **env},
                "seeds": point_seeds,
            }
    blobs = {}  # an SB3 model's bytes, by evaluation: sent to the worker, not saved with the task
    for name, task in evals.items():
        if isinstance(task["operator"], Path):
            task["model_sha256"] = _sha(task["operator"])
            if task["operator"].suffix == ".zip":
                blobs[name] = task["operator"].read_bytes()
            task["operator"] = _model_record(task["operator"])
        else:
            task["model_sha256"] = None
    # evals/<name>.json holds {"task": ..., "result": ...}; reused when the saved task is this one
    results, computed = backends.run_cached(
        _evaluate_task,
        evals,
        out / "evals",
        send=lambda name, task: {**task, "model_zip": blobs[name]} if name in blobs else task,
        progress=progress,
        desc="evaluate",
        backend=backend,
        workers=workers,
        address=address,
    )
    pending = [name for name in evals if name in set(computed)]

    acceptance = []
    for cell in cells(alphas, KIs):
        for p in accept_plants:
            tr, pd = results[f"accept__{cell.name}__{p}__trained"], results[f"accept__{cell.name}__{p}__pd"]
            paired = paired_difference(tr, pd)
            diff = {k: paired["metrics"]["return"][k] for k in ("mean", "ci95", "better", "n")}
            acceptance.append(
                {
                    "cell": cell.name,
                    **cell.options(),
                    "plant": p,
                    "substeps": None,  # the plant's default
                    "paired": {
                        m: {k: v for k, v in d.items() if k != "differences"} for m, d in paired["metrics"].items()
                    },
                    "episodes": tr["episodes"],
                    **{f"trained_{k}": tr[k] for k in tr if k.startswith(("mean_", "ci95_"))},
                    **{f"pd_{k}": pd[k] for k in pd if k.startswith(("mean_", "ci95_"))},
                    "trained_failures": tr["failures"],
                    "pd_failures": pd["failures"],
                    "difference": diff,
                    "accepted": diff["ci95"] is not None and diff["ci95"][0] > 0,
                    "against_cmaes": _against(tr, results.get(f"accept__{cell.name}__{p}__cmaes")),
                }
            )
    from consensus_env.envs.core import make_config

    weights = make_config()
    if weights.w_effort != SHIP_W_EFFORT:
        raise RuntimeError(f"the env's w_effort {weights.w_effort} is not SHIP_W_EFFORT {SHIP_W_EFFORT}")
    points = []
    for cell in cells(alphas, KIs):
        for key in [f"w{w:g}" for w in w_efforts] + ["pd", "zero"]:
            r = results[f"point__{cell.name}__{key}"]
            per = r["per_episode"]
            # the evaluation ran under the env's weights: take them from the env's configuration
            track = [
                -(e["return"] + weights.w_effort * e["effort_l2"]) / weights.w_track for e in per if not e["failed"]
            ]
            points.append(
                {
                    "cell": cell.name,
                    "controller": cell.controller,
                    "alpha": cell.alpha,
                    "KI": cell.KI,
                    "operator": key,
                    "w_effort": float(key[1:]) if key.startswith("w") else None,
                    "mean_effort_l2": r["mean_effort_l2"],
                    "ci95_effort_l2": r["ci95_effort_l2"],
                    "mean_tracking": float(np.mean(track)) if track else None,
                    "ci95_tracking": confidence_interval(track) if len(track) > 1 else None,
                    "mean_final_distance": r["mean_final_distance"],
                    "ci95_final_distance": r["ci95_final_distance"],
                    "failures": r["failures"],
                    "episodes": r["episodes"],
                }
            )
    curves = {}
    for cell in cells(alphas, KIs):
        curves[cell.name] = [_read_curve(out / "runs" / _run_dir(cell, SHIP_W_EFFORT, s)) for s in seeds]
    cost = {name: json.loads((out / "runs" / name / "settings.json").read_text())["train_seconds"] for name in runs}
    summary = {
        "settings": {
            "algo": algo,
            "alphas": list(alphas),
            "KIs": list(KIs),
            "w_efforts": list(w_efforts),
            "seeds": list(seeds),
            "timesteps": timesteps,
            "plant": plant,
            "substeps": substeps,
            "accept_seeds": [accept_seeds[0], accept_seeds[-1]] if accept_seeds else [],
            "frontier_seeds": [point_seeds[0], point_seeds[-1]] if point_seeds else [],
        },
        "acceptance": acceptance,
        "points": points,
        "train_seconds": {"total": round(sum(cost.values()), 1), "runs": len(cost), "per_run": cost},
        "computed": {"runs": todo, "evals": pending},
        "wall_seconds": round(time.perf_counter() - t0, 1),
        "train_wall_seconds": round(train_seconds, 1),
    }
    if ship:
        summary["shipped"], summary["not_shipped"] = _ship(out, alphas, KIs, seeds[0], acceptance, algo)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1, allow_nan=False) + "\n")
    atomic_write_text(out / "acceptance.md", acceptance_table(acceptance) + "\n")
    atomic_write_text(out / "frontier.md", frontier_table(points) + "\n")
    plot_frontier(out / "frontier.png", points)
    plot_curves(out / "learning_curves.png", curves, seeds)
    return summary


def _against(trained: dict, linear: dict | None) -> dict | None:
    """The paired difference of the returns, trained minus the shipped CMA-ES operator on the
    same episodes (None without one: a CMA-ES grid, or a cell that ships no CMA-ES operator)."""
    if linear is None:
        return None
    paired = paired_difference(trained, linear)["metrics"]["return"]
    return {"mean_return": linear["mean_return"], **{k: paired[k] for k in ("mean", "ci95", "better", "n")}}


def _bar(progress: bool, total: int, desc: str):
    if not progress or not total:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="task", file=sys.stderr, dynamic_ncols=True)


def _read_curve(run_dir: Path) -> dict:
    import csv

    with open(run_dir / "learning_curve.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in ("timesteps", "mean_return", "mean_effort_l2")} | {
        "pd_return": json.loads((run_dir / "settings.json").read_text())["pd_reference"]["mean_return"]
    }


def _ship(out: Path, alphas, KIs, seed: int, acceptance, algo: str = "cmaes") -> tuple[list[str], list[str]]:
    """Copy each accepted cell's operator (accepted on every plant of the acceptance) to
    ``baselines/models/``, with its acceptance rows in the file (an SB3 zip: in its
    ``consensus_env.json`` member); the others are not shipped, and a shipped file of a cell
    that is no longer accepted is removed (so ``trained_policy`` never finds a refused model)."""
    from ..policies import trained

    shipped, refused = [], []
    for cell in cells(alphas, KIs):
        rows = [r for r in acceptance if r["cell"] == cell.name]
        dest = trained.MODELS_DIR / trained.shipped_name(algo, cell)
        if not rows or not all(r["accepted"] for r in rows):
            refused.append(cell.name)
            dest.unlink(missing_ok=True)
            continue
        src = out / "runs" / _run_dir(cell, SHIP_W_EFFORT, seed) / _model_file(algo)
        if algo == "cmaes":
            record = json.loads(src.read_text())
            record["acceptance"] = rows
            atomic_write_text(dest, json.dumps(record, indent=1, sort_keys=True, allow_nan=False) + "\n")
        else:
            data = with_metadata(src.read_bytes(), {"acceptance": rows})
            if len(data) >= trained.MAX_MODEL_BYTES:
                raise ValueError(f"{src} is {len(data)} bytes, over the shipped-model limit {trained.MAX_MODEL_BYTES}")
            atomic_write_bytes(dest, data)
        shipped.append(str(dest))
    return shipped, refused


# --- command line ----------------------------------------------------------------------------------
def _per_algo(key: str) -> str:
    return "; ".join(f"{a} {_show(d[key])}" for a, d in ALGO_DEFAULTS.items())


def _show(value) -> str:
    return ",".join(f"{v:g}" for v in value) if isinstance(value, tuple) else str(value)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--algo",
        choices=ALGOS,
        default="cmaes",
        help="the learner: cmaes (the linear operators, default), ppo or sac (stable-baselines3, the train defaults)",
    )
    OUT.add(parser, help=f"output directory (default per algo: {_per_algo('out')})")
    parser.add_argument("--alphas", type=arg_float_list("--alphas"), default=list(ALPHAS), help="dynamic alphas")
    parser.add_argument("--KIs", type=arg_float_list("--KIs"), default=list(KIS), help="kinematic KIs (alpha = 0)")
    parser.add_argument(
        "--w-efforts",
        type=arg_float_list("--w-efforts"),
        default=None,
        help=f"effort weights of the frontier (default per algo: {_per_algo('w_efforts')})",
    )
    parser.add_argument(
        "--seeds",
        type=arg_int_list("--seeds"),
        default=None,
        help=f"training seeds (default per algo: {_per_algo('seeds')})",
    )
    TIMESTEPS.add(
        parser,
        type=arg_int("--timesteps"),
        default=None,
        help=f"agent steps per training run (default per algo: {_per_algo('timesteps')})",
    )
    PLANT.add(parser, default="analytic", help="training plant (default analytic)")
    SUBSTEPS.add(parser, default=1, help="plant steps per control period in training")
    parser.add_argument("--accept-episodes", type=arg_int("--accept-episodes"), default=ACCEPT_EPISODES)
    parser.add_argument(
        "--accept-plants", type=lambda t: t.split(","), default=list(PLANTS), help="plants of the acceptance"
    )
    parser.add_argument("--frontier-episodes", type=arg_int("--frontier-episodes"), default=FRONTIER_EPISODES)
    BACKEND.add(parser)
    WORKERS.add(parser)
    ADDRESS.add(parser)
    SHIP.add(
        parser,
        help="copy each accepted cell's first-seed operator (with its acceptance) to baselines/models/",
    )
    NO_PROGRESS.add(parser)


def run(args) -> int:
    try:
        summary = frontier(
            args.out,
            algo=args.algo,
            alphas=args.alphas,
            KIs=args.KIs,
            w_efforts=args.w_efforts,
            seeds=args.seeds,
            timesteps=args.timesteps,
            plant=args.plant,
            substeps=args.substeps,
            accept_episodes=args.accept_episodes,
            accept_plants=args.accept_plants,
            frontier_episodes=args.frontier_episodes,
            backend=args.backend,
            workers=args.workers,
            address=args.address,
            ship=args.ship,
            progress=not args.no_progress,
        )
    except (ValueError, FileNotFoundError, ImportError) as exc:
        print(f"consensus-env frontier: {exc}", file=sys.stderr)
        return 2
    print(acceptance_table(summary["acceptance"]))
    print()
    print(frontier_table(summary["points"]))
    t = summary["train_seconds"]
    out = ALGO_DEFAULTS[args.algo]["out"] if args.out is None else args.out
    print(f"\n{t['runs']} training runs, {t['total'] / 3600:.2f} h of single-core training; files in {out}")
    return 0
