"""The record of a training run, shared by the SB3 runs (:mod:`baselines.training.run`) and the
CMA-ES runs (:mod:`baselines.training.es`): the files a run writes, its settings record, the PD
reference and base operator it is measured against, and the closing writes.
"""

from __future__ import annotations

import csv
import io
import json
import platform
from pathlib import Path

import numpy as np

from consensus_env.files import agg_figure, atomic_write_bytes, png_bytes

from ..experiments.evaluate import compact
from ..policies.scripted import base_record as scripted_record
from ..policies.trained import base_record
from .config import CSV_COLUMNS, TrainConfig

__all__ = [
    "pd_operator",
    "base_operator",
    "run_files",
    "run_settings",
    "finish_run",
    "tensorboard_available",
    "curve_csv_bytes",
    "curve_png_bytes",
    "library_versions",
]


def pd_operator(cfg: TrainConfig):
    """The paper's PD human for ``cfg``'s env: the learning curve's yardstick and, with
    ``base="pd"``, the operator a run's model corrects."""
    import consensus_env

    from ..policies.scripted import PDPolicy

    return PDPolicy.for_env(
        consensus_env.parallel_env(operators=cfg.operators or {"operator_0": 0}, **cfg.env_options())
    )


def base_operator(cfg: TrainConfig):
    """The base operator of a residual run (``cfg.base``): the PD operator, the cell's shipped
    CMA-ES operator (``base="cmaes"``; FileNotFoundError naming the cell when none ships), or None
    for ``base="none"``."""
    if cfg.base == "none":
        return None
    if cfg.base == "cmaes":
        from consensus_env.cell import Cell

        from ..policies.trained import trained_policy

        linear = trained_policy(Cell(cfg.controller, cfg.alpha, cfg.KI), algo="cmaes")
        pd = pd_operator(cfg)
        if scripted_record(linear.base) != scripted_record(pd):
            raise ValueError(
                f"base 'cmaes': {linear.path.name} corrects a PD operator of other settings than this run's "
                f"env ({scripted_record(linear.base)} against {scripted_record(pd)})"
            )
        return linear
    return pd_operator(cfg)


def curve_csv_bytes(rows) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in rows:
        w.writerow([r["timesteps"]] + [repr(float(r[k])) for k in CSV_COLUMNS[1:]])
    return buf.getvalue().encode()


def curve_png_bytes(rows, reference: dict, title: str) -> bytes:
    t = np.array([r["timesteps"] for r in rows], dtype=float)
    fig = agg_figure(figsize=(9, 3.6), layout="constrained")
    for ax, key, label in zip(
        fig.subplots(1, 2), ("return", "effort_l2"), ("mean eval return", "mean effort_l2 (N$^2$ s)")
    ):
        m = np.array([r[f"mean_{key}"] for r in rows])
        s = np.array([r[f"std_{key}"] for r in rows])
        ax.plot(t, m, marker="o", ms=3, label="trained (deterministic)")
        ax.fill_between(t, m - s, m + s, alpha=0.25)
        ax.axhline(reference[f"mean_{key}"], color="k", ls="--", lw=1, label="PD operator (paper)")
        ax.set_xlabel("timesteps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle(title, fontsize=9)
    return png_bytes(fig)


def library_versions() -> dict:
    """Versions of Python and of the libraries a run can depend on (None: not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    import consensus_env

    found: dict[str, str | None] = {"python": platform.python_version(), "numpy": np.__version__}
    for name in ("torch", "stable_baselines3", "gymnasium", "cma", "numba"):
        try:
            found[name] = version(name.replace("_", "-"))
        except PackageNotFoundError:
            found[name] = None
    found["consensus_env"] = consensus_env.__version__
    return found


def run_files(out: Path, model_name: str) -> dict[str, Path]:
    """The files a run writes into ``out`` (``model_name``: model.zip or model.json)."""
    return {
        "model": out / model_name,
        "csv": out / "learning_curve.csv",
        "png": out / "learning_curve.png",
        "settings": out / "settings.json",
    }


def run_settings(cfg: TrainConfig, out, rows, reference: dict, base, seconds: float, steps: int, **extra) -> dict:
    """The record of a finished run (``settings.json`` and the model's metadata): the
    settings, the command, the cost, the final evaluation (the last curve row), the PD
    reference, the base and the library versions, plus ``extra``."""
    return {
        "run_name": cfg.run_name,
        "config": cfg.to_json(),
        "command": cfg.command(out),
        "timesteps_done": int(steps),
        "train_seconds": round(seconds, 1),
        "steps_per_second": round(steps / seconds, 1),
        "eval_seeds": list(cfg.eval_seeds),
        **extra,
        "final_eval": {k: rows[-1][k] for k in (*CSV_COLUMNS, "failures")},
        "pd_reference": compact(reference),
        "base": base_record(base),
        "versions": library_versions(),
    }


def finish_run(cfg: TrainConfig, out: Path, files: dict, settings: dict, rows, reference: dict) -> dict:
    """Write the learning-curve figure and ``settings.json`` (the model is written by the
    caller); return what :func:`train_config` returns."""
    atomic_write_bytes(files["png"], curve_png_bytes(rows, reference, cfg.run_name))
    paths = {k: str(v) for k, v in files.items()}
    atomic_write_bytes(
        files["settings"], (json.dumps({**settings, "files": paths}, indent=2, sort_keys=True) + "\n").encode()
    )
    return {**settings, "out": str(out), "files": paths, "curve": rows}


def tensorboard_available() -> bool:
    """Whether ``tensorboard`` is installed: runs then also write a TensorBoard log into
    ``DIR/tensorboard`` (``tensorboard --logdir DIR``)."""
    import importlib.util

    return importlib.util.find_spec("tensorboard") is not None
